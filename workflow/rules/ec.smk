# EC (the Event Camera Dataset): synthetic EC-layout folders (the default source) or downloaded ones, their
# rectification into the normalized sequence, and the EC-RPE pairs. EC names its sequences without a number
# (shapes_rotation), so its rules use their own wildcard, ec_sequence (paths and helpers: common.smk).

if CFG["ec"]["source"] == "synthetic":

    rule synthesize_ec_sequence:
        output:
            **ec_text_files(f"{EC_RAW}/{{ec_sequence}}"),
            run_id=f"{EC_RAW}/{{ec_sequence}}/events.txt.run_id",
        params:
            cfg=lambda w: params_json_of("ec.synthetic"),
            out_dir=lambda w: ec_raw(w.ec_sequence),
        threads: 1
        log:
            "logs/data/synthesize_ec_{ec_sequence}.log",
        benchmark:
            "logs/bench/synthesize_ec_sequence/{ec_sequence}.tsv"
        shell:
            "einexus --threads {threads} synth-ec-sequence --params {params.cfg:q}"
            " --sequence {wildcards.ec_sequence} --out-dir {params.out_dir} --run-id {output.run_id} &> {log}"

else:

    rule download_ec_sequence:
        output:
            **ec_text_files(f"{EC_RAW}/{{ec_sequence}}"),
        params:
            cfg=lambda w: params_json_of("ec.url", "ec.checksums", "download"),
            out_dir=lambda w: ec_raw(w.ec_sequence),
        log:
            "logs/data/download_ec_{ec_sequence}.log",
        benchmark:
            "logs/bench/download_ec_sequence/{ec_sequence}.tsv"
        shell:
            "einexus download-ec-sequence --params {params.cfg:q} --sequence {wildcards.ec_sequence}"
            " --out-dir {params.out_dir} &> {log}"


rule rectify_ec:
    input:
        **ec_text_files(f"{EC_RAW}/{{ec_sequence}}"),
    output:
        seq="data/rectified/ec/{ec_sequence}.h5",
        run_id="data/rectified/ec/{ec_sequence}.h5.run_id",
    params:
        cfg=lambda w: params_json_of("ec.source", "ec.crop"),
        folder=lambda w: ec_raw(w.ec_sequence),
    log:
        "logs/data/rectify_ec_{ec_sequence}.log",
    benchmark:
        "logs/bench/rectify_ec/{ec_sequence}.tsv"
    shell:
        "einexus rectify-ec --params {params.cfg:q} --sequence {wildcards.ec_sequence}"
        " --folder {params.folder} --out {output.seq} --run-id {output.run_id} &> {log}"


rule ec_benchmark:
    input:
        test=[ec_rectified(s) for s in EC_TEST],
    output:
        pairs=EC_PAIRS,
        run_id=f"{EC_PAIRS}.run_id",
    params:
        cfg=lambda w: params_json_of("ec.dt_ms", "benchmark.ec"),
    log:
        "logs/benchmark/ec_benchmark.log",
    benchmark:
        "logs/bench/ec_benchmark.tsv"
    shell:
        "einexus ec-benchmark --params {params.cfg:q} --test {input.test} --out {output.pairs}"
        " --run-id {output.run_id} &> {log}"
