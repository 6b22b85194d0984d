# Benchmark stage: the MVSEC-RPE pairs (and the training pairs later stages use), and their figure.
# With benchmark.mvsec.pairs: authors, the test pairs come from the authors' indices, which count the depth
# frames of the raw _gt.hdf5 files: those are inputs then.
AUTHORS_PAIRS = CFG["benchmark"]["mvsec"]["pairs"] == "authors"


rule mvsec_benchmark:
    input:
        test=[rectified(s) for s in MVSEC_TEST],
        train=[rectified(s) for s in MVSEC_TRAIN],
        raw_gt=[mvsec_raw(s, "gt") for s in MVSEC_TEST] if AUTHORS_PAIRS else [],
    output:
        pairs=MVSEC_PAIRS,
        train_pairs="data/benchmarks/mvsec_train_pairs.csv",
        run_id=f"{MVSEC_PAIRS}.run_id",
    params:
        cfg=lambda w: params_json_of("benchmark.mvsec", "lfd.dt_ms"),
    log:
        "logs/benchmark/mvsec_benchmark.log",
    benchmark:
        "logs/bench/mvsec_benchmark.tsv"
    shell:
        "einexus benchmark --params {params.cfg:q} --test {input.test} --train {input.train}"
        " --out {output.pairs} --train-out {output.train_pairs} --run-id {output.run_id}"
        " --raw-gt {input.raw_gt} &> {log}"


rule figure_benchmark_pairs:
    input:
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        png="results/figure_benchmark_pairs.png",
        run_id="results/figure_benchmark_pairs.png.run_id",
    params:
        cfg=lambda w: params_json_of("benchmark", "lfd.dt_ms"),
    log:
        "logs/benchmark/figure_benchmark_pairs.log",
    benchmark:
        "logs/bench/figure_benchmark_pairs.tsv"
    shell:
        "einexus figure-pairs --params {params.cfg:q} --pairs {input.pairs} --sequences {input.sequences}"
        " --out {output.png} --run-id {output.run_id} &> {log}"
