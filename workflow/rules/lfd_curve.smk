# results/figure_lfd_steps.{csv,png}: each extractor's main student distilled again from each init, its
# validation and its test RPE AUC@20 (MNN, lfd.curve.num_pairs pairs) at step 0 and every lfd.curve.every
# steps; one job per {extractor, init}, then one that gathers and draws them (einexus/steps/lfd_curve.py).


rule lfd_curve:
    input:
        model=image_extractor("{extractor}"),
        cache="data/lfd/mvsec/{extractor}/teacher_views.h5",
        sequences=[rectified(s) for s in MVSEC_TRAIN],
        image_features=IMAGE_FEATURES,
        test_pairs=MVSEC_PAIRS,
        test_sequences=[rectified(s) for s in MVSEC_TEST],
    output:
        student="models/lfd/mvsec/{extractor}/curve_{student_init}.pt",
        csv=lfd_curve_csv("{extractor}", "{student_init}"),
        run_id=f"{lfd_curve_csv('{extractor}', '{student_init}')}.run_id",
    wildcard_constraints:
        student_init="|".join(LFD_CURVE_INITS),
    params:
        cfg=lambda w: params_json_of(*LFD_CURVE_PARAMS),
        infer_dt_ms=RPE_DT_MS,
    log:
        "logs/lfd/curve_{extractor}_{student_init}.log",
    benchmark:
        "logs/bench/lfd_curve_{extractor}_{student_init}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} lfd-curve --params {params.cfg:q} --student-init {wildcards.student_init}"
        " --extractor-file {input.model} --cache {input.cache} --sequences {input.sequences}"
        " --image-features {input.image_features} --test-pairs {input.test_pairs}"
        " --test-sequences {input.test_sequences} --infer-dt-ms {params.infer_dt_ms} --out {output.student}"
        " --csv {output.csv} --run-id {output.run_id} &> {log}"


rule figure_lfd_steps:
    input:
        [lfd_curve_csv(e, i) for e in EXTRACTORS for i in LFD_CURVE_INITS],
    output:
        csv="results/figure_lfd_steps.csv",
        png="results/figure_lfd_steps.png",
        run_id="results/figure_lfd_steps.csv.run_id",
    params:
        cfg=lambda w: params_json(),
    log:
        "logs/lfd/figure_lfd_steps.log",
    benchmark:
        "logs/bench/figure_lfd_steps.tsv"
    shell:
        "einexus figure-lfd-steps --params {params.cfg:q} --curves {input:q} --out {output.csv}"
        " --figure {output.png} --run-id {output.run_id} &> {log}"
