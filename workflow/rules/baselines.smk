# Event-to-video baselines: weights (downloaded, trained here or the user's), reconstructions of each test
# sequence, E_I's features on them, then the image-image evaluations (MNN and the Image-Image LightGlues:
# f.s., f.t. and the released one).


rule download_firenet:
    output:
        FIRENET_DOWNLOAD,
    params:
        cfg=lambda w: params_json_of("baselines.firenet", "download"),
    log:
        "logs/baselines/download_firenet.log",
    benchmark:
        "logs/bench/download_firenet.tsv"
    shell:
        "einexus download-firenet --params {params.cfg:q} --out {output} &> {log}"


rule train_reconstruction:
    input:
        sequences=[rectified(s) for s in MVSEC_TRAIN],
    output:
        model="models/reconstruction/{baseline}.pt",
        run_id="models/reconstruction/{baseline}.pt.run_id",
    params:
        # only what the training reads: choosing another baseline's weights must not retrain this one
        cfg=lambda w: params_json_of("baselines.training", "baselines.num_bins"),
    wildcard_constraints:
        baseline="|".join(re.escape(b) for b in TRAINABLE_BASELINES),
    log:
        "logs/baselines/train_{baseline}.log",
    benchmark:
        "logs/bench/train_reconstruction_{baseline}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} train-reconstruction --params {params.cfg:q} --method {wildcards.baseline:q}"
        " --sequences {input.sequences} --out {output.model:q} --run-id {output.run_id:q} &> {log:q}"


rule reconstruct:
    input:
        weights=lambda w: reconstruction_weights(w.baseline),
        sequence=rectified("{sequence}"),
    output:
        frames=reconstructed("{baseline}", "{sequence}"),
        run_id=f"{reconstructed('{baseline}', '{sequence}')}.run_id",
    params:
        cfg=lambda w: params_json_of(),  # no config key: the network and its voxel bins come with the weights
    log:
        "logs/baselines/reconstruct_{baseline}_{sequence}.log",
    benchmark:
        "logs/bench/reconstruct_{baseline}_{sequence}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} reconstruct --params {params.cfg:q} --method {wildcards.baseline:q}"
        " --weights {input.weights:q} --sequence {input.sequence} --out {output.frames:q}"
        " --run-id {output.run_id:q} &> {log:q}"


rule reconstructed_features:
    input:
        model=image_extractor("{extractor}"),
        reconstructions=lambda w: [reconstructed(w.baseline, s) for s in MVSEC_TEST],
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        store=RECONSTRUCTED_FEATURES,
        run_id=f"{RECONSTRUCTED_FEATURES}.run_id",
    params:
        cfg=lambda w: params_json("evaluation"),
    log:
        "logs/evaluate/reconstructed_features_{extractor}_{baseline}.log",
    benchmark:
        "logs/bench/reconstructed_features_{extractor}_{baseline}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} reconstructed-features --params {params.cfg:q}"
        " --extractor-file {input.model} --reconstructions {input.reconstructions:q} --pairs {input.pairs}"
        " --sequences {input.sequences} --out {output.store:q} --run-id {output.run_id:q} &> {log:q}"


rule rpe_baseline:
    input:
        unpack(baseline_matcher),
        model=image_extractor("{extractor}"),
        images=IMAGE_FEATURES,
        reconstructed=RECONSTRUCTED_FEATURES,
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        **eval_outputs("rpe", "{baseline}_{matcher}"),
    params:
        cfg=lambda w: params_json("evaluation"),
        infer_dt_ms=RPE_DT_MS,
        matcher=lambda w, input: f"--matcher-file {shlex.quote(input.matcher)}" if "matcher" in input.keys() else "",
    wildcard_constraints:
        matcher=r"mnn|lg-scratch|lg-finetune|lg-released",
    log:
        "logs/evaluate/rpe_{extractor}_{baseline}_{matcher}.log",
    benchmark:
        "logs/bench/rpe_{extractor}_{baseline}_{matcher}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} rpe --params {params.cfg:q} --method {wildcards.baseline:q}"
        " --extractor-file {input.model} --image-features {input.images}"
        " --reconstructed-features {input.reconstructed:q} {params.matcher} --pairs {input.pairs}"
        " --sequences {input.sequences} --infer-dt-ms {params.infer_dt_ms} --out {output.per_item:q}"
        " --summary {output.summary:q} --run-id {output.run_id:q} &> {log:q}"


rule similarity_baseline:
    input:
        model=image_extractor("{extractor}"),
        images=IMAGE_FEATURES,
        reconstructed=RECONSTRUCTED_FEATURES,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        **eval_outputs("similarity", "{baseline}_mnn"),
    params:
        cfg=lambda w: params_json("evaluation"),
        infer_dt_ms=RPE_DT_MS,
    log:
        "logs/evaluate/similarity_{extractor}_{baseline}.log",
    benchmark:
        "logs/bench/similarity_{extractor}_{baseline}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} similarity --params {params.cfg:q} --method {wildcards.baseline:q}"
        " --extractor-file {input.model} --image-features {input.images}"
        " --reconstructed-features {input.reconstructed:q} --sequences {input.sequences}"
        " --infer-dt-ms {params.infer_dt_ms} --out {output.per_item:q} --summary {output.summary:q}"
        " --run-id {output.run_id:q} &> {log:q}"


rule figure_reconstructions:
    input:
        reconstructions=[reconstructed(b, s) for b in RUN_BASELINES for s in MVSEC_TEST],
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        png="results/figure_reconstructions.png",
        csv="results/table_reconstruction.csv",
        runs="results/table_reconstruction.runs.csv",
    params:
        cfg=lambda w: params_json("baselines"),
    log:
        "logs/baselines/figure_reconstructions.log",
    benchmark:
        "logs/bench/figure_reconstructions.tsv"
    shell:
        "einexus figure-reconstructions --params {params.cfg:q} --reconstructions {input.reconstructions:q}"
        " --sequences {input.sequences} --out {output.png} --table {output.csv} --runs {output.runs} &> {log}"
