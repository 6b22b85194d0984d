# Local Feature Distillation: the frozen teacher's outputs on the training views are cached once per
# extractor, then one student is trained per {representation, dt_ms, losses}.


rule lfd_teacher_cache:
    input:
        model=image_extractor("{extractor}"),
        sequences=[rectified(s) for s in MVSEC_TRAIN],
    output:
        cache="data/lfd/mvsec/{extractor}/teacher_views.h5",
        run_id="data/lfd/mvsec/{extractor}/teacher_views.h5.run_id",
    params:
        cfg=lambda w: teacher_cache_params_json(),
    log:
        "logs/lfd/teacher_cache_{extractor}.log",
    benchmark:
        "logs/bench/lfd_teacher_cache_{extractor}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} teacher-cache --params {params.cfg:q} --extractor-file {input.model}"
        " --sequences {input.sequences} --out {output.cache} --run-id {output.run_id} &> {log}"


rule lfd:
    input:
        model=image_extractor("{extractor}"),
        cache="data/lfd/mvsec/{extractor}/teacher_views.h5",
        sequences=[rectified(s) for s in MVSEC_TRAIN],
    output:
        student="models/lfd/mvsec/{extractor}/{representation}_dt{dt_ms}_{losses}.pt",
        run_id="models/lfd/mvsec/{extractor}/{representation}_dt{dt_ms}_{losses}.pt.run_id",
    params:
        cfg=lambda w: student_params_json(),
    log:
        "logs/lfd/{extractor}/{representation}_dt{dt_ms}_{losses}.log",
    benchmark:
        "logs/bench/lfd_{extractor}_{representation}_dt{dt_ms}_{losses}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} lfd --params {params.cfg:q} --extractor-file {input.model}"
        " --cache {input.cache} --sequences {input.sequences} --representation {wildcards.representation}"
        " --dt-ms {wildcards.dt_ms} --losses {wildcards.losses:q} --out {output.student}"
        " --run-id {output.run_id} &> {log}"
