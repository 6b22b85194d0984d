# results/diagnostics_{extractor}.{csv,md}: where Ours loses RPE against Image-Image, on validation pairs of
# the training sequences (einexus/report/pair_diagnostics.py). The evaluations are MVSEC-RPE's, run on those
# pairs and the training sequences, so that what they show may steer a choice without the test pairs.
rule validation_pairs:
    input:
        MVSEC_TRAIN_PAIRS,
    output:
        VAL_PAIRS,
    params:
        cfg=lambda w: params_json_of("diagnostics.num_pairs"),
    log:
        "logs/benchmark/validation_pairs.log",
    benchmark:
        "logs/bench/validation_pairs.tsv"
    shell:
        "einexus validation-pairs --params {params.cfg:q} --train-pairs {input} --out {output} &> {log}"


rule validation_image_features:
    input:
        model=image_extractor("{extractor}"),
        pairs=VAL_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TRAIN],
    output:
        store=VAL_IMAGE_FEATURES,
        run_id=f"{VAL_IMAGE_FEATURES}.run_id",
    params:
        cfg=lambda w: params_json("evaluation"),
    log:
        "logs/diagnostics/image_features_{extractor}.log",
    benchmark:
        "logs/bench/validation_image_features_{extractor}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} image-features --params {params.cfg:q} --extractor-file {input.model}"
        " --pairs {input.pairs} --sequences {input.sequences} --out {output.store} --run-id {output.run_id}"
        " &> {log}"


rule validation_rpe:
    input:
        unpack(diagnosed_student),
        model=image_extractor("{extractor}"),
        images=VAL_IMAGE_FEATURES,
        pairs=VAL_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TRAIN],
    output:
        **eval_outputs("rpe", "{diagnosed}_mnn", "mvsec_val"),
    wildcard_constraints:
        diagnosed="|".join(re.escape(m) for m in DIAGNOSED_METHODS),
    params:
        cfg=lambda w: params_json("evaluation"),
        method=lambda w: "ours" if w.diagnosed.startswith("ours-") else w.diagnosed,
        student=lambda w, input: f"--student {shlex.quote(input.student)}" if "student" in input.keys() else "",
        infer_dt_ms=RPE_DT_MS,
    log:
        "logs/diagnostics/rpe_{extractor}_{diagnosed}.log",
    benchmark:
        "logs/bench/validation_rpe_{extractor}_{diagnosed}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} rpe --params {params.cfg:q} --method {params.method}"
        " --extractor-file {input.model} --image-features {input.images} {params.student} --pairs {input.pairs}"
        " --sequences {input.sequences} --infer-dt-ms {params.infer_dt_ms} --out {output.per_item:q}"
        " --summary {output.summary:q} --run-id {output.run_id:q} &> {log:q}"


rule pair_diagnostics:
    input:
        per_pair=[validation_rpe("{extractor}", m) for m in DIAGNOSED_METHODS],
        pairs=VAL_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TRAIN],
    output:
        csv="results/diagnostics_{extractor}.csv",
        markdown="results/diagnostics_{extractor}.md",
        run_id="results/diagnostics_{extractor}.csv.run_id",
    params:
        cfg=lambda w: params_json_of("evaluation.count_failures", "lfd.dt_ms", "diagnostics"),
    log:
        "logs/diagnostics/pair_diagnostics_{extractor}.log",
    benchmark:
        "logs/bench/pair_diagnostics_{extractor}.tsv"
    shell:
        "einexus pair-diagnostics --params {params.cfg:q} --items {input.per_pair:q} --pairs {input.pairs}"
        " --sequences {input.sequences} --out {output.csv} --markdown {output.markdown}"
        " --run-id {output.run_id} &> {log}"
