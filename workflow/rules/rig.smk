# The supplement's depth-aware rig (its EVIMO2 experiment), on synthetic data: an event camera and a
# higher-resolution RGB camera with known extrinsics (einexus.data.synthetic_rig). The MVSEC rules are reused
# with `use rule`: LFD on RGB frames reprojected into the event camera with its depth (lfd_teacher_cache,
# lfd), and the HyperE2VID baseline reconstructs the event camera with the network the MVSEC rules train.
# The evaluation estimates the extrinsic relative pose (event camera at t vs RGB frame at t), by MNN and, for
# Ours, by a LightGlue trained on the rig (event windows against the RGB camera's original frames).

wildcard_constraints:
    rig_sequence=r"[a-z][a-z0-9_]*",
    init="scratch|finetune",


rule synthesize_rig_sequence:
    output:
        event=rig_file("event", "{rig_sequence}"),
        rgb=rig_file("rgb", "{rig_sequence}"),
        run_id=rig_file("event", "{rig_sequence}") + ".run_id",
    params:
        cfg=lambda w: params_json_of("synthetic", "evimo2.synthetic"),
    log:
        "logs/evimo2/data/synthesize_{rig_sequence}.log",
    benchmark:
        "logs/bench/evimo2/synthesize_{rig_sequence}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} synth-rig-sequence --params {params.cfg:q} --sequence {wildcards.rig_sequence}"
        " --event-out {output.event} --rgb-out {output.rgb} --run-id {output.run_id} &> {log}"


rule rig_reproject:
    input:
        event=rig_file("event", "{rig_sequence}"),
        rgb=rig_file("rgb", "{rig_sequence}"),
    output:
        seq=rig_file("reprojected", "{rig_sequence}"),
        run_id=rig_file("reprojected", "{rig_sequence}") + ".run_id",
    params:
        cfg=lambda w: params_json(),
    log:
        "logs/evimo2/data/reproject_{rig_sequence}.log",
    benchmark:
        "logs/bench/evimo2/reproject_{rig_sequence}.tsv"
    shell:
        "einexus rig-reproject --params {params.cfg:q} --event {input.event} --rgb {input.rgb}"
        " --out {output.seq} --run-id {output.run_id} &> {log}"


use rule lfd_teacher_cache as rig_lfd_teacher_cache with:
    input:
        model=image_extractor("{extractor}"),
        sequences=rig_files("reprojected", RIG_TRAIN),
    output:
        cache="data/lfd/evimo2/{extractor}/teacher_views.h5",
        run_id="data/lfd/evimo2/{extractor}/teacher_views.h5.run_id",
    log:
        "logs/evimo2/lfd/teacher_cache_{extractor}.log",
    benchmark:
        "logs/bench/evimo2/lfd_teacher_cache_{extractor}.tsv"


use rule lfd as rig_lfd with:
    input:
        model=image_extractor("{extractor}"),
        cache="data/lfd/evimo2/{extractor}/teacher_views.h5",
        sequences=rig_files("reprojected", RIG_TRAIN),
    output:
        student="models/lfd/evimo2/{extractor}/{representation}_dt{dt_ms}_{losses}.pt",
        run_id="models/lfd/evimo2/{extractor}/{representation}_dt{dt_ms}_{losses}.pt.run_id",
    log:
        "logs/evimo2/lfd/{extractor}/{representation}_dt{dt_ms}_{losses}.log",
    benchmark:
        "logs/bench/evimo2/lfd_{extractor}_{representation}_dt{dt_ms}_{losses}.tsv"


use rule reconstruct as rig_reconstruct with:
    input:
        weights=lambda w: reconstruction_weights(w.baseline),
        sequence=rig_file("event", "{rig_sequence}"),
    output:
        frames=reconstructed("{baseline}", "{rig_sequence}", "evimo2"),
        run_id=f"{reconstructed('{baseline}', '{rig_sequence}', 'evimo2')}.run_id",
    log:
        "logs/evimo2/baselines/reconstruct_{baseline}_{rig_sequence}.log",
    benchmark:
        "logs/bench/evimo2/reconstruct_{baseline}_{rig_sequence}.tsv"


rule rig_rpe_ours:
    input:
        model=image_extractor("{extractor}"),
        student=student("{extractor}", "{student}", "evimo2"),
        events=rig_files("event", RIG_TEST),
        rgb=rig_files("rgb", RIG_TEST),
    output:
        **eval_outputs("rpe", "ours-{student}_mnn", "evimo2"),
    params:
        cfg=lambda w: params_json_of("evaluation", "evimo2.num_pairs"),
        infer_dt_ms=RIG_DT_MS,
    log:
        "logs/evimo2/evaluate/rpe_{extractor}_ours-{student}.log",
    benchmark:
        "logs/bench/evimo2/rpe_{extractor}_ours-{student}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} rig-rpe --params {params.cfg:q} --method ours --extractor-file {input.model}"
        " --student {input.student:q} --event-sequences {input.events} --rgb-sequences {input.rgb}"
        " --infer-dt-ms {params.infer_dt_ms} --out {output.per_item:q} --summary {output.summary:q}"
        " --run-id {output.run_id:q} &> {log:q}"


rule rig_rpe_baseline:
    input:
        model=image_extractor("{extractor}"),
        reconstructions=lambda w: [reconstructed(w.baseline, s, "evimo2") for s in RIG_TEST],
        events=rig_files("event", RIG_TEST),
        rgb=rig_files("rgb", RIG_TEST),
    output:
        **eval_outputs("rpe", "{baseline}_mnn", "evimo2"),
    params:
        cfg=lambda w: params_json_of("evaluation", "evimo2.num_pairs"),
        infer_dt_ms=RIG_DT_MS,  # the frames' selection only: every method sees the same pairs
    log:
        "logs/evimo2/evaluate/rpe_{extractor}_{baseline}.log",
    benchmark:
        "logs/bench/evimo2/rpe_{extractor}_{baseline}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} rig-rpe --params {params.cfg:q} --method {wildcards.baseline:q}"
        " --extractor-file {input.model} --reconstructions {input.reconstructions:q}"
        " --event-sequences {input.events} --rgb-sequences {input.rgb} --infer-dt-ms {params.infer_dt_ms}"
        " --out {output.per_item:q} --summary {output.summary:q} --run-id {output.run_id:q} &> {log:q}"


rule rig_lightglue:
    input:
        unpack(lambda w: lightglue_init_input(w.extractor, f"ours-{w.student}", w.init)),
        model=image_extractor("{extractor}"),
        student=student("{extractor}", "{student}", "evimo2"),
        events=rig_files("event", RIG_TRAIN),
        rgb=rig_files("rgb", RIG_TRAIN),
    output:
        matcher="models/lightglue/evimo2/{extractor}/ours-{student}_{init}.pt",
        run_id="models/lightglue/evimo2/{extractor}/ours-{student}_{init}.pt.run_id",
    params:
        cfg=lambda w: params_json_of(*LIGHTGLUE_TRAINING, "evaluation"),
        init_from=lambda w: lightglue_init_from(w.extractor, f"ours-{w.student}", w.init),
    log:
        "logs/evimo2/lightglue/{extractor}_ours-{student}_{init}.log",
    benchmark:
        "logs/bench/evimo2/lightglue_{extractor}_ours-{student}_{init}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} rig-lightglue --params {params.cfg:q} --init {wildcards.init}"
        " {params.init_from} --extractor-file {input.model} --student {input.student:q}"
        " --event-sequences {input.events} --rgb-sequences {input.rgb} --out {output.matcher:q}"
        " --run-id {output.run_id:q} &> {log:q}"


rule rig_rpe_lightglue:
    input:
        model=image_extractor("{extractor}"),
        student=student("{extractor}", "{student}", "evimo2"),
        matcher="models/lightglue/evimo2/{extractor}/ours-{student}_{init}.pt",
        events=rig_files("event", RIG_TEST),
        rgb=rig_files("rgb", RIG_TEST),
    output:
        **eval_outputs("rpe", "ours-{student}_lg-{init}", "evimo2"),
    params:
        cfg=lambda w: params_json_of("evaluation", "evimo2.num_pairs"),
        infer_dt_ms=RIG_DT_MS,
    log:
        "logs/evimo2/evaluate/rpe_{extractor}_ours-{student}_lg-{init}.log",
    benchmark:
        "logs/bench/evimo2/rpe_{extractor}_ours-{student}_lg-{init}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} rig-rpe --params {params.cfg:q} --method ours --extractor-file {input.model}"
        " --student {input.student:q} --matcher-file {input.matcher:q} --event-sequences {input.events}"
        " --rgb-sequences {input.rgb} --infer-dt-ms {params.infer_dt_ms} --out {output.per_item:q}"
        " --summary {output.summary:q} --run-id {output.run_id:q} &> {log:q}"
