# Data stage: synthetic MVSEC (the default source) and rectification into the normalized sequence.

if CFG["mvsec"]["source"] == "synthetic":

    rule synthesize_mvsec_calibration:
        output:
            camchain=f"{MVSEC_RAW}/{{scene}}/{{scene}}_calib/camchain-imucam-{{scene}}.yaml",
            x_map=f"{MVSEC_RAW}/{{scene}}/{{scene}}_calib/{{scene}}_left_x_map.txt",
            y_map=f"{MVSEC_RAW}/{{scene}}/{{scene}}_calib/{{scene}}_left_y_map.txt",
            run_id=f"{MVSEC_RAW}/{{scene}}/{{scene}}_calib/camchain-imucam-{{scene}}.yaml.run_id",
        params:
            cfg=lambda w: params_json("synthetic"),
            out_dir=lambda w: mvsec_calib_dir(w.scene),
        log:
            "logs/data/calibration_{scene}.log",
        benchmark:
            "logs/bench/synthesize_mvsec_calibration/{scene}.tsv"
        shell:
            "einexus synth-calibration --params {params.cfg:q} --scene {wildcards.scene}"
            " --out-dir {params.out_dir} --run-id {output.run_id} &> {log}"

    rule synthesize_mvsec_sequence:
        input:
            camchain=f"{MVSEC_RAW}/{{scene}}/{{scene}}_calib/camchain-imucam-{{scene}}.yaml",
            x_map=f"{MVSEC_RAW}/{{scene}}/{{scene}}_calib/{{scene}}_left_x_map.txt",
            y_map=f"{MVSEC_RAW}/{{scene}}/{{scene}}_calib/{{scene}}_left_y_map.txt",
        output:
            data=f"{MVSEC_RAW}/{{scene}}/{{sequence}}_data.hdf5",
            gt=f"{MVSEC_RAW}/{{scene}}/{{sequence}}_gt.hdf5",
            run_id=f"{MVSEC_RAW}/{{scene}}/{{sequence}}_data.hdf5.run_id",
        params:
            cfg=lambda w: params_json("synthetic"),
            calib_dir=lambda w: mvsec_calib_dir(w.scene),
        threads: 1
        log:
            "logs/data/synthesize_{scene}_{sequence}.log",
        benchmark:
            "logs/bench/synthesize_mvsec_sequence/{scene}_{sequence}.tsv"
        shell:
            "einexus --threads {threads} synth-sequence --params {params.cfg:q} --sequence {wildcards.sequence}"
            " --calib-dir {params.calib_dir} --data {output.data} --gt {output.gt} --run-id {output.run_id}"
            " &> {log}"

else:

    rule download_mvsec_calibration:
        output:
            camchain=f"{MVSEC_RAW}/{{scene}}/{{scene}}_calib/camchain-imucam-{{scene}}.yaml",
            x_map=f"{MVSEC_RAW}/{{scene}}/{{scene}}_calib/{{scene}}_left_x_map.txt",
            y_map=f"{MVSEC_RAW}/{{scene}}/{{scene}}_calib/{{scene}}_left_y_map.txt",
        params:
            cfg=lambda w: params_json("mvsec", "download"),
            out_dir=lambda w: mvsec_calib_dir(w.scene),
        log:
            "logs/data/download_calibration_{scene}.log",
        benchmark:
            "logs/bench/download_mvsec_calibration/{scene}.tsv"
        shell:
            "einexus download-mvsec-calibration --params {params.cfg:q} --scene {wildcards.scene}"
            " --out-dir {params.out_dir} &> {log}"

    rule download_mvsec_recording:
        output:
            f"{MVSEC_RAW}/{{scene}}/{{sequence}}_{{kind}}.hdf5",
        params:
            cfg=lambda w: params_json("mvsec", "download"),
        wildcard_constraints:
            kind="data|gt",
        log:
            "logs/data/download_{scene}_{sequence}_{kind}.log",
        benchmark:
            "logs/bench/download_mvsec_recording/{scene}_{sequence}_{kind}.tsv"
        shell:
            "einexus download-mvsec-recording --params {params.cfg:q} --sequence {wildcards.sequence}"
            " --kind {wildcards.kind} --out {output} &> {log}"


rule rectify_mvsec:
    input:
        data=lambda w: mvsec_raw(w.sequence, "data"),
        gt=lambda w: mvsec_raw(w.sequence, "gt"),
        camchain=lambda w: f"{mvsec_calib_dir(scene_of(w.sequence))}/camchain-imucam-{scene_of(w.sequence)}.yaml",
    output:
        seq="data/rectified/mvsec/{sequence}.h5",
        run_id="data/rectified/mvsec/{sequence}.h5.run_id",
    params:
        cfg=lambda w: params_json("mvsec"),
        calib_dir=lambda w: mvsec_calib_dir(scene_of(w.sequence)),
    log:
        "logs/data/rectify_{sequence}.log",
    benchmark:
        "logs/bench/rectify_mvsec/{sequence}.tsv"
    shell:
        "einexus rectify --params {params.cfg:q} --sequence {wildcards.sequence} --data {input.data}"
        " --gt {input.gt} --calib-dir {params.calib_dir} --out {output.seq} --run-id {output.run_id} &> {log}"
