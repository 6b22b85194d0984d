# The paper's tables and figures, each from the summaries of the evaluations it needs (read by run id).


# results/<file>.csv -> (the table's name in einexus.report.tables, the summaries it reads)
TABLES = {
    "table_rpe": (
        "rpe_mvsec",
        [rpe_summary(e, m) for e in EXTRACTORS for m in ("image-image", "teacher-events", f"ours-{MAIN_STUDENT}")]
        + [rpe_summary(e, m, f"lg-{i}") for e in EXTRACTORS for m, i in lightglue_matchers(e)]
        + [rpe_summary(e, b, m) for e in EXTRACTORS for b in RUN_BASELINES for m in ["mnn", *image_image_matcher_slugs(e)]],
    ),
    "table_similarity": (
        "similarity",
        [similarity_summary(e, "teacher-events", LFD["dt_ms"]) for e in EXTRACTORS]
        + [similarity_summary(e, f"ours-{MAIN_STUDENT}", LFD["dt_ms"]) for e in EXTRACTORS]
        + [baseline_similarity_summary(e, b) for e in EXTRACTORS for b in RUN_BASELINES],
    ),
    "table_representation": (
        "representation",
        [ours_similarity_summary(ABLATION["extractor"], r, LFD["dt_ms"], LFD["losses"], LFD["dt_ms"]) for r in ABLATION["representations"]]
        + [baseline_similarity_summary(ABLATION["extractor"], b) for b in RUN_BASELINES],
    ),
    "table_loss_ablation": (
        "loss_ablation",
        [ours_similarity_summary(ABLATION["extractor"], LFD["representation"], LFD["dt_ms"], l, LFD["dt_ms"]) for l in ABLATION["losses"]],
    ),
    "table_ec_rpe": (
        "rpe_ec",
        [rpe_summary(e, m, dataset="ec") for e in EC_EXTRACTORS for m in ("image-image", f"ours-{EC_STUDENT}")]
        + [rpe_summary(e, b, dataset="ec") for e in EC_EXTRACTORS for b in RUN_BASELINES],
    ),
    "table_mma_he_ec": (
        "mma_he_ec",
        [similarity_summary(e, f"ours-{EC_STUDENT}", EC_DT_MS, "ec") for e in EC_EXTRACTORS]
        + [baseline_similarity_summary(e, b, "ec") for e in EC_EXTRACTORS for b in RUN_BASELINES],
    ),
    "table_evimo2": (
        "evimo2",
        [rpe_summary(e, m, dataset="evimo2") for e in RIG_EXTRACTORS for m in (f"ours-{MAIN_STUDENT}", RIG_BASELINE)]
        + [rpe_summary(e, f"ours-{MAIN_STUDENT}", f"lg-{rig_lightglue_init(e)}", "evimo2") for e in RIG_EXTRACTORS],
    ),
}
# Rows the workflow cannot produce offline, shown with their reason (einexus.report.tables.NotRun).
NOT_RUN = {
    "table_rpe": [
        f"{e}|{m}|{LIGHTGLUE_INITS['finetune']}|no official {e} image-image LightGlue offline (lightglue.official.{e})"
        for e in LG["finetune"]
        if not lightglue_official(e)
        for m in [IMAGE_IMAGE, *(BASELINE_DISPLAY_NAMES[b] for b in RUN_BASELINES)]
    ]
    + [
        f"{e}|{BASELINE_DISPLAY_NAMES[b]}|{m}|no {BASELINE_DISPLAY_NAMES[b]} weights offline (baselines.weights.{b}: "
        "a path, or download with internet)"
        for e in EXTRACTORS
        for b in SKIPPED_BASELINES
        for m in map(matcher_label, ["mnn", *image_image_matcher_slugs(e)])
    ],
    "table_ec_rpe": [
        f"{e}|{BASELINE_DISPLAY_NAMES[b]}|MNN|no {BASELINE_DISPLAY_NAMES[b]} weights offline (baselines.weights.{b}: "
        "a path, or download with internet)"
        for e in EC_EXTRACTORS
        for b in SKIPPED_BASELINES
    ],
}
TEMPORAL_INPUTS = [
    ours_similarity_summary(ABLATION["extractor"], LFD["representation"], dt, LFD["losses"], infer)
    for dt in ABLATION["dt_ms"]
    for infer in SIM_DT_MS
] + [baseline_similarity_summary(ABLATION["extractor"], b) for b in RUN_BASELINES]  # the flat lines


rule table:
    input:
        lambda w: TABLES[w.file][1],
    output:
        csv="results/{file}.csv",
        markdown="results/{file}.md",
        runs="results/{file}.runs.csv",
        run_id="results/{file}.csv.run_id",
    params:
        cfg=lambda w: params_json("evaluation"),
        table=lambda w: TABLES[w.file][0],
        not_run=lambda w: " ".join(f"--not-run {shlex.quote(r)}" for r in NOT_RUN.get(w.file, [])),
    wildcard_constraints:
        file="|".join(TABLES),
    log:
        "logs/tables/{file}.log",
    benchmark:
        "logs/bench/{file}.tsv"
    shell:
        "einexus table --params {params.cfg:q} --table {params.table} --summaries {input:q} --out {output.csv}"
        " --markdown {output.markdown} --runs {output.runs} --run-id {output.run_id} {params.not_run} &> {log}"


rule figure_temporal:
    input:
        TEMPORAL_INPUTS,
    output:
        csv="results/figure_temporal.csv",
        png="results/figure_temporal.png",
        run_id="results/figure_temporal.csv.run_id",
    params:
        cfg=lambda w: params_json("evaluation"),
    log:
        "logs/tables/figure_temporal.log",
    benchmark:
        "logs/bench/figure_temporal.tsv"
    shell:
        "einexus figure-temporal --params {params.cfg:q} --summaries {input:q} --out {output.csv}"
        " --figure {output.png} --run-id {output.run_id} &> {log}"


rule table_inference_time:
    input:
        models=[image_extractor(e) for e in EXTRACTORS],
        students=[student(e, MAIN_STUDENT) for e in EXTRACTORS],
        matchers=[matcher(e, f"ours-{MAIN_STUDENT}", "scratch") for e in EXTRACTORS],
        baseline_weights=[reconstruction_weights(b) for b in RUN_BASELINES],
        baseline_models=[image_extractor(TIMED_WITH[b]) for b in RUN_BASELINES],
        baseline_matchers=[matcher(TIMED_WITH[b], "image-image", "scratch") for b in RUN_BASELINES],
        pairs=MVSEC_PAIRS,
        sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        csv="results/table_inference_time.csv",
        markdown="results/table_inference_time.md",
        run_id="results/table_inference_time.csv.run_id",
    params:
        cfg=lambda w: params_json_of("evaluation", "extractors.device", "inference_time", "baselines"),
        baselines=" ".join(RUN_BASELINES),
    log:
        "logs/tables/table_inference_time.log",
    benchmark:
        "logs/bench/table_inference_time.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} inference-time --params {params.cfg:q} --extractor-files {input.models}"
        " --students {input.students:q} --matcher-files {input.matchers:q} --baselines {params.baselines}"
        " --baseline-weights {input.baseline_weights:q} --baseline-extractor-files {input.baseline_models}"
        " --baseline-matcher-files {input.baseline_matchers:q} --pairs {input.pairs}"
        " --sequences {input.sequences} --out {output.csv} --markdown {output.markdown}"
        " --run-id {output.run_id} &> {log}"


# results/claims.{csv,md}: the per-pair files of Tables 2 and 3 and Ours' per-frame files of Tables 4, 5 and
# Fig. 6 (the reconstruction baselines' similarity rows take part in no claim); each beside its summary.
# results/claims_rpe.{csv,md}: Table 2's claims alone, from the main job's files, so that the default run
# (results/table_rpe.csv) has its claims in seconds more; the others are listed there as not tested.
CLAIMS_SUMMARIES = list(
    dict.fromkeys(
        TABLES["table_rpe"][1]
        + TABLES["table_ec_rpe"][1]
        + [
            s
            for s in TABLES["table_representation"][1] + TABLES["table_loss_ablation"][1] + TEMPORAL_INPUTS
            if Path(s).name.startswith("ours-")
        ]
    )
)
MVSEC_NOT_RUN = [f"mvsec|{r}" for r in NOT_RUN["table_rpe"]]
CLAIMS_SCOPES = {  # results/<name>.csv -> (its summaries, its rows that cannot run)
    "claims": (CLAIMS_SUMMARIES, MVSEC_NOT_RUN + [f"ec|{r}" for r in NOT_RUN["table_ec_rpe"]]),
    "claims_rpe": (TABLES["table_rpe"][1], MVSEC_NOT_RUN),
}


rule claims:
    input:
        per_item=lambda w: [s.removesuffix(".summary.csv") + ".csv" for s in CLAIMS_SCOPES[w.claims][0]],
        summaries=lambda w: CLAIMS_SCOPES[w.claims][0],
    output:
        csv="results/{claims}.csv",
        markdown="results/{claims}.md",
        runs="results/{claims}.runs.csv",
        run_id="results/{claims}.csv.run_id",
    wildcard_constraints:
        claims="|".join(CLAIMS_SCOPES),
    params:
        cfg=lambda w: params_json("claims"),
        not_run=lambda w: " ".join(f"--not-run {shlex.quote(r)}" for r in CLAIMS_SCOPES[w.claims][1]),
    log:
        "logs/tables/{claims}.log",
    benchmark:
        "logs/bench/{claims}.tsv"
    shell:
        "einexus claims --params {params.cfg:q} --items {input.per_item:q} --out {output.csv}"
        " --markdown {output.markdown} --runs {output.runs} --run-id {output.run_id} {params.not_run} &> {log}"
