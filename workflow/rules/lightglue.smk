# LightGlue stage: training features of both sides, then one matcher per {extractor, method, init}, then
# its RPE evaluation. Methods: image-image, ours-{student}; inits: scratch (f.s.), finetune (f.t.), and
# released: lightglue.official as it was published, not trained here, in a matcher file of its own so that
# the same evaluation rules run it (the LG (released) rows, for extractors that have one).


rule lightglue_images:
    input:
        model=image_extractor("{extractor}"),
        pairs=MVSEC_TRAIN_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TRAIN],
    output:
        store="data/lightglue/mvsec/{extractor}/train_images.h5",
        run_id="data/lightglue/mvsec/{extractor}/train_images.h5.run_id",
    params:
        cfg=lambda w: params_json_of(*LIGHTGLUE_PAIRS, "evaluation"),
    log:
        "logs/lightglue/images_{extractor}.log",
    benchmark:
        "logs/bench/lightglue_images_{extractor}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} lightglue-images --params {params.cfg:q} --extractor-file {input.model}"
        " --pairs {input.pairs} --sequences {input.sequences} --out {output.store} --run-id {output.run_id}"
        " &> {log}"


rule lightglue_events:
    input:
        student=student("{extractor}", "{student}"),
        pairs=MVSEC_TRAIN_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TRAIN],
    output:
        store="data/lightglue/mvsec/{extractor}/train_events_{student}.h5",
        run_id="data/lightglue/mvsec/{extractor}/train_events_{student}.h5.run_id",
    params:
        cfg=lambda w: params_json_of(*LIGHTGLUE_PAIRS, "evaluation", "lfd.dt_ms"),
    log:
        "logs/lightglue/events_{extractor}_{student}.log",
    benchmark:
        "logs/bench/lightglue_events_{extractor}_{student}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} lightglue-events --params {params.cfg:q} --student {input.student}"
        " --pairs {input.pairs} --sequences {input.sequences} --out {output.store:q} --run-id {output.run_id:q}"
        " &> {log:q}"


rule lightglue_image_image:
    input:
        unpack(lambda w: lightglue_init_input(w.extractor, "image-image", w.init)),
        model=image_extractor("{extractor}"),
        images="data/lightglue/mvsec/{extractor}/train_images.h5",
        pairs=MVSEC_TRAIN_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TRAIN],
    output:
        matcher=matcher("{extractor}", "image-image", "{init}"),
        run_id=f"{matcher('{extractor}', 'image-image', '{init}')}.run_id",
    params:
        cfg=lambda w: params_json_of(*LIGHTGLUE_TRAINING, "evaluation"),
        init_from=lambda w: lightglue_init_from(w.extractor, "image-image", w.init),
    log:
        "logs/lightglue/{extractor}_image-image_{init}.log",
    benchmark:
        "logs/bench/lightglue_{extractor}_image-image_{init}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} lightglue --params {params.cfg:q} --method image-image --init {wildcards.init}"
        " {params.init_from} --extractor-file {input.model} --images {input.images} --pairs {input.pairs}"
        " --sequences {input.sequences} --out {output.matcher} --run-id {output.run_id} &> {log}"


rule lightglue_ours:
    input:
        unpack(lambda w: lightglue_init_input(w.extractor, f"ours-{w.student}", w.init)),
        model=image_extractor("{extractor}"),
        images="data/lightglue/mvsec/{extractor}/train_images.h5",
        events="data/lightglue/mvsec/{extractor}/train_events_{student}.h5",
        student=student("{extractor}", "{student}"),
        pairs=MVSEC_TRAIN_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TRAIN],
    output:
        matcher=matcher("{extractor}", "ours-{student}", "{init}"),
        run_id=f"{matcher('{extractor}', 'ours-{student}', '{init}')}.run_id",
    params:
        cfg=lambda w: params_json_of(*LIGHTGLUE_TRAINING, "evaluation"),
        init_from=lambda w: lightglue_init_from(w.extractor, f"ours-{w.student}", w.init),
    log:
        "logs/lightglue/{extractor}_ours-{student}_{init}.log",
    benchmark:
        "logs/bench/lightglue_{extractor}_ours-{student}_{init}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} lightglue --params {params.cfg:q} --method ours --init {wildcards.init}"
        " {params.init_from} --extractor-file {input.model} --images {input.images} --events {input.events:q}"
        " --student {input.student:q} --pairs {input.pairs} --sequences {input.sequences}"
        " --out {output.matcher:q} --run-id {output.run_id:q} &> {log:q}"


rule lightglue_released_image_image:
    input:
        unpack(lambda w: lightglue_released_input(w.extractor)),
        model=image_extractor("{extractor}"),
    output:
        matcher=matcher("{extractor}", "image-image", "released"),
        run_id=f"{matcher('{extractor}', 'image-image', 'released')}.run_id",
    params:
        cfg=lambda w: params_json_of(),
        official=lambda w: shlex.quote(lightglue_official(w.extractor)),
    log:
        "logs/lightglue/{extractor}_image-image_released.log",
    benchmark:
        "logs/bench/lightglue_{extractor}_image-image_released.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} lightglue-released --params {params.cfg:q} --method image-image"
        " --official {params.official} --extractor-file {input.model} --out {output.matcher}"
        " --run-id {output.run_id} &> {log}"


rule lightglue_released_ours:
    input:
        unpack(lambda w: lightglue_released_input(w.extractor)),
        model=image_extractor("{extractor}"),
        student=student("{extractor}", "{student}"),
    output:
        matcher=matcher("{extractor}", "ours-{student}", "released"),
        run_id=f"{matcher('{extractor}', 'ours-{student}', 'released')}.run_id",
    params:
        cfg=lambda w: params_json_of(),
        official=lambda w: shlex.quote(lightglue_official(w.extractor)),
    log:
        "logs/lightglue/{extractor}_ours-{student}_released.log",
    benchmark:
        "logs/bench/lightglue_{extractor}_ours-{student}_released.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} lightglue-released --params {params.cfg:q} --method ours"
        " --official {params.official} --extractor-file {input.model} --student {input.student:q}"
        " --out {output.matcher:q} --run-id {output.run_id:q} &> {log:q}"


rule rpe_lightglue_reference:
    input:
        model=image_extractor("{extractor}"),
        images=IMAGE_FEATURES,
        matcher=matcher("{extractor}", "image-image", "{init}"),
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        **eval_outputs("rpe", "image-image_lg-{init}"),
    wildcard_constraints:
        init=r"scratch|finetune|released",
    params:
        cfg=lambda w: params_json("evaluation"),
        infer_dt_ms=RPE_DT_MS,
    log:
        "logs/evaluate/rpe_{extractor}_image-image_lg-{init}.log",
    benchmark:
        "logs/bench/rpe_{extractor}_image-image_lg-{init}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} rpe --params {params.cfg:q} --method image-image"
        " --extractor-file {input.model} --image-features {input.images} --matcher-file {input.matcher}"
        " --pairs {input.pairs} --sequences {input.sequences} --infer-dt-ms {params.infer_dt_ms}"
        " --out {output.per_item} --summary {output.summary} --run-id {output.run_id} &> {log}"


rule rpe_lightglue_ours:
    input:
        model=image_extractor("{extractor}"),
        images=IMAGE_FEATURES,
        matcher=matcher("{extractor}", "ours-{student}", "{init}"),
        student=student("{extractor}", "{student}"),
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        **eval_outputs("rpe", "ours-{student}_lg-{init}"),
    wildcard_constraints:
        init=r"scratch|finetune|released",
    params:
        cfg=lambda w: params_json("evaluation"),
        infer_dt_ms=RPE_DT_MS,
    log:
        "logs/evaluate/rpe_{extractor}_ours-{student}_lg-{init}.log",
    benchmark:
        "logs/bench/rpe_{extractor}_ours-{student}_lg-{init}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} rpe --params {params.cfg:q} --method ours"
        " --extractor-file {input.model} --image-features {input.images} --matcher-file {input.matcher:q}"
        " --student {input.student:q} --pairs {input.pairs} --sequences {input.sequences}"
        " --infer-dt-ms {params.infer_dt_ms} --out {output.per_item:q} --summary {output.summary:q}"
        " --run-id {output.run_id:q} &> {log:q}"


FIGURE_EXTRACTOR = LG["figure_extractor"]
FIGURE_INIT = "finetune" if FIGURE_EXTRACTOR in LG["finetune"] else "scratch"


rule figure_matches:
    input:
        model=image_extractor(FIGURE_EXTRACTOR),
        images=IMAGE_FEATURES.format(extractor=FIGURE_EXTRACTOR),
        student=student(FIGURE_EXTRACTOR, MAIN_STUDENT),
        matcher=matcher(FIGURE_EXTRACTOR, f"ours-{MAIN_STUDENT}", FIGURE_INIT),
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        "results/figure_matches.png",
    params:
        cfg=lambda w: params_json("evaluation", "benchmark"),
        infer_dt_ms=RPE_DT_MS,
    log:
        "logs/lightglue/figure_matches.log",
    benchmark:
        "logs/bench/figure_matches.tsv"
    shell:
        "einexus figure-matches --params {params.cfg:q} --method ours --extractor-file {input.model}"
        " --image-features {input.images} --student {input.student:q} --matcher-file {input.matcher:q}"
        " --pairs {input.pairs} --sequences {input.sequences} --infer-dt-ms {params.infer_dt_ms}"
        " --out {output} &> {log}"


SWEEP_EXTRACTOR = CFG["evaluation"]["nms_topk"]["extractor"]
SWEEP_INIT = "finetune" if SWEEP_EXTRACTOR in LG["finetune"] else "scratch"


rule figure_nms_topk:
    input:
        model=image_extractor(SWEEP_EXTRACTOR),
        student=student(SWEEP_EXTRACTOR, MAIN_STUDENT),
        matcher=matcher(SWEEP_EXTRACTOR, f"ours-{MAIN_STUDENT}", SWEEP_INIT),
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        csv="results/figure_nms_topk.csv",
        png="results/figure_nms_topk.png",
        run_id="results/figure_nms_topk.csv.run_id",
    params:
        cfg=lambda w: params_json("evaluation"),
        infer_dt_ms=RPE_DT_MS,
    log:
        "logs/lightglue/figure_nms_topk.log",
    benchmark:
        "logs/bench/figure_nms_topk.tsv"
    shell:
        "einexus figure-nms-topk --params {params.cfg:q} --extractor-file {input.model}"
        " --student {input.student:q} --matcher-file {input.matcher:q} --pairs {input.pairs}"
        " --sequences {input.sequences} --infer-dt-ms {params.infer_dt_ms} --out {output.csv}"
        " --figure {output.png} --run-id {output.run_id} &> {log}"


CURVE = LG["curve"]


rule figure_lightglue_steps:
    input:
        unpack(lambda w: lightglue_init_input(CURVE["extractor"], f"ours-{MAIN_STUDENT}", CURVE["init"])),
        model=image_extractor(CURVE["extractor"]),
        images=f"data/lightglue/mvsec/{CURVE['extractor']}/train_images.h5",
        events=f"data/lightglue/mvsec/{CURVE['extractor']}/train_events_{MAIN_STUDENT}.h5",
        student=student(CURVE["extractor"], MAIN_STUDENT),
        pairs=MVSEC_TRAIN_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TRAIN],
        image_features=IMAGE_FEATURES.format(extractor=CURVE["extractor"]),
        test_pairs=MVSEC_PAIRS,
        test_sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        matcher=f"models/lightglue/mvsec/{CURVE['extractor']}/curve_{CURVE['init']}.pt",
        csv="results/figure_lightglue_steps.csv",
        png="results/figure_lightglue_steps.png",
        run_id="results/figure_lightglue_steps.csv.run_id",
    params:
        cfg=lambda w: params_json("lightglue", "evaluation", "benchmark"),
        init=CURVE["init"],
        init_from=lambda w: lightglue_init_from(CURVE["extractor"], f"ours-{MAIN_STUDENT}", CURVE["init"]),
        infer_dt_ms=RPE_DT_MS,
    log:
        "logs/lightglue/figure_lightglue_steps.log",
    benchmark:
        "logs/bench/figure_lightglue_steps.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} lightglue-curve --params {params.cfg:q} --init {params.init}"
        " {params.init_from} --extractor-file {input.model} --images {input.images} --events {input.events:q}"
        " --student {input.student:q} --pairs {input.pairs} --sequences {input.sequences}"
        " --image-features {input.image_features} --test-pairs {input.test_pairs}"
        " --test-sequences {input.test_sequences} --infer-dt-ms {params.infer_dt_ms} --out {output.matcher}"
        " --csv {output.csv} --figure {output.png} --run-id {output.run_id} &> {log}"
