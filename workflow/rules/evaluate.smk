# Evaluation: one job per {task, extractor, method}; a per-pair (or per-frame) CSV and a one-row summary.
# Methods: image-image (RPE only), teacher-events (the teacher on event-count images), ours-{student}.
# The image side (E_I on the frames) is computed once per extractor by image_features and read by all.


rule image_features:
    input:
        model=image_extractor("{extractor}"),
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        store=IMAGE_FEATURES,
        run_id=f"{IMAGE_FEATURES}.run_id",
    params:
        cfg=lambda w: params_json("evaluation"),
    log:
        "logs/evaluate/image_features_{extractor}.log",
    benchmark:
        "logs/bench/image_features_{extractor}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} image-features --params {params.cfg:q} --extractor-file {input.model}"
        " --pairs {input.pairs} --sequences {input.sequences} --out {output.store} --run-id {output.run_id}"
        " &> {log}"


rule rpe_reference:
    input:
        model=image_extractor("{extractor}"),
        images=IMAGE_FEATURES,
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        **eval_outputs("rpe", "{method}_mnn"),
    params:
        cfg=lambda w: params_json("evaluation"),
        infer_dt_ms=RPE_DT_MS,
    log:
        "logs/evaluate/rpe_{extractor}_{method}.log",
    benchmark:
        "logs/bench/rpe_{extractor}_{method}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} rpe --params {params.cfg:q} --method {wildcards.method}"
        " --extractor-file {input.model} --image-features {input.images} --pairs {input.pairs}"
        " --sequences {input.sequences}"
        " --infer-dt-ms {params.infer_dt_ms} --out {output.per_item} --summary {output.summary} --run-id {output.run_id}"
        " &> {log}"


rule rpe_ours:
    input:
        model=image_extractor("{extractor}"),
        images=IMAGE_FEATURES,
        student=student("{extractor}", "{student}"),
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        **eval_outputs("rpe", "ours-{student}_mnn"),
    params:
        cfg=lambda w: params_json("evaluation"),
        infer_dt_ms=RPE_DT_MS,
    log:
        "logs/evaluate/rpe_{extractor}_ours-{student}.log",
    benchmark:
        "logs/bench/rpe_{extractor}_ours-{student}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} rpe --params {params.cfg:q} --method ours"
        " --extractor-file {input.model} --image-features {input.images} --student {input.student}"
        " --pairs {input.pairs}"
        " --sequences {input.sequences} --infer-dt-ms {params.infer_dt_ms} --out {output.per_item:q}"
        " --summary {output.summary:q} --run-id {output.run_id:q} &> {log:q}"


rule similarity_reference:
    input:
        model=image_extractor("{extractor}"),
        images=IMAGE_FEATURES,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        **eval_outputs("similarity", "{method}_infer{dt_ms}_mnn"),
    params:
        cfg=lambda w: params_json("evaluation"),
    log:
        "logs/evaluate/similarity_{extractor}_{method}_infer{dt_ms}.log",
    benchmark:
        "logs/bench/similarity_{extractor}_{method}_infer{dt_ms}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} similarity --params {params.cfg:q} --method {wildcards.method}"
        " --extractor-file {input.model} --image-features {input.images} --sequences {input.sequences}"
        " --infer-dt-ms {wildcards.dt_ms}"
        " --out {output.per_item} --summary {output.summary} --run-id {output.run_id} &> {log}"


rule similarity_ours:
    input:
        model=image_extractor("{extractor}"),
        images=IMAGE_FEATURES,
        student=student("{extractor}", "{student}"),
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        **eval_outputs("similarity", "ours-{student}_infer{dt_ms}_mnn"),
    params:
        cfg=lambda w: params_json("evaluation"),
    log:
        "logs/evaluate/similarity_{extractor}_ours-{student}_infer{dt_ms}.log",
    benchmark:
        "logs/bench/similarity_{extractor}_ours-{student}_infer{dt_ms}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} similarity --params {params.cfg:q} --method ours"
        " --extractor-file {input.model} --image-features {input.images} --student {input.student}"
        " --sequences {input.sequences}"
        " --infer-dt-ms {wildcards.dt_ms} --out {output.per_item:q} --summary {output.summary:q}"
        " --run-id {output.run_id:q} &> {log:q}"
