# EC-RPE (the paper's Table 3) and MMA, MR and HE on EC (the supplement): the MVSEC rules reused with
# `use rule`, on EC's sequences and with EC's view of the config (einexus.config.ec_view: the event window
# ec.dt_ms, top-ec.k). The baselines reconstruct with the networks that the MVSEC rules train or fetch.


use rule lfd_teacher_cache as ec_lfd_teacher_cache with:
    input:
        model=image_extractor("{extractor}"),
        sequences=[ec_rectified(s) for s in EC_TRAIN],
    output:
        cache="data/lfd/ec/{extractor}/teacher_views.h5",
        run_id="data/lfd/ec/{extractor}/teacher_views.h5.run_id",
    params:
        cfg=lambda w: teacher_cache_params_json(EC_CFG),
    log:
        "logs/ec/lfd/teacher_cache_{extractor}.log",
    benchmark:
        "logs/bench/ec/lfd_teacher_cache_{extractor}.tsv"


use rule lfd as ec_lfd with:
    input:
        model=image_extractor("{extractor}"),
        cache="data/lfd/ec/{extractor}/teacher_views.h5",
        sequences=[ec_rectified(s) for s in EC_TRAIN],
    output:
        student="models/lfd/ec/{extractor}/{representation}_dt{dt_ms}_{losses}.pt",
        run_id="models/lfd/ec/{extractor}/{representation}_dt{dt_ms}_{losses}.pt.run_id",
    params:
        cfg=lambda w: student_params_json(EC_CFG),
    log:
        "logs/ec/lfd/{extractor}/{representation}_dt{dt_ms}_{losses}.log",
    benchmark:
        "logs/bench/ec/lfd_{extractor}_{representation}_dt{dt_ms}_{losses}.tsv"


use rule image_features as ec_image_features with:
    input:
        model=image_extractor("{extractor}"),
        pairs=EC_PAIRS,
        sequences=[ec_rectified(s) for s in EC_TEST],
    output:
        store=EC_IMAGE_FEATURES,
        run_id=f"{EC_IMAGE_FEATURES}.run_id",
    params:
        cfg=lambda w: ec_params_json("evaluation"),
    log:
        "logs/ec/evaluate/image_features_{extractor}.log",
    benchmark:
        "logs/bench/ec/image_features_{extractor}.tsv"


use rule rpe_reference as ec_rpe_reference with:
    input:
        model=image_extractor("{extractor}"),
        images=EC_IMAGE_FEATURES,
        pairs=EC_PAIRS,
        sequences=[ec_rectified(s) for s in EC_TEST],
    output:
        **eval_outputs("rpe", "{method}_mnn", "ec"),
    params:
        cfg=lambda w: ec_params_json("evaluation"),
        infer_dt_ms=EC_DT_MS,
    log:
        "logs/ec/evaluate/rpe_{extractor}_{method}.log",
    benchmark:
        "logs/bench/ec/rpe_{extractor}_{method}.tsv"


use rule rpe_ours as ec_rpe_ours with:
    input:
        model=image_extractor("{extractor}"),
        images=EC_IMAGE_FEATURES,
        student=student("{extractor}", "{student}", "ec"),
        pairs=EC_PAIRS,
        sequences=[ec_rectified(s) for s in EC_TEST],
    output:
        **eval_outputs("rpe", "ours-{student}_mnn", "ec"),
    params:
        cfg=lambda w: ec_params_json("evaluation"),
        infer_dt_ms=EC_DT_MS,
    log:
        "logs/ec/evaluate/rpe_{extractor}_ours-{student}.log",
    benchmark:
        "logs/bench/ec/rpe_{extractor}_ours-{student}.tsv"


use rule similarity_ours as ec_similarity_ours with:
    input:
        model=image_extractor("{extractor}"),
        images=EC_IMAGE_FEATURES,
        student=student("{extractor}", "{student}", "ec"),
        sequences=[ec_rectified(s) for s in EC_TEST],
    output:
        **eval_outputs("similarity", "ours-{student}_infer{dt_ms}_mnn", "ec"),
    params:
        cfg=lambda w: ec_params_json("evaluation"),
    log:
        "logs/ec/evaluate/similarity_{extractor}_ours-{student}_infer{dt_ms}.log",
    benchmark:
        "logs/bench/ec/similarity_{extractor}_ours-{student}_infer{dt_ms}.tsv"


use rule reconstruct as ec_reconstruct with:
    input:
        weights=lambda w: reconstruction_weights(w.baseline),
        sequence=ec_rectified("{ec_sequence}"),
    output:
        frames=reconstructed("{baseline}", "{ec_sequence}", "ec"),
        run_id=f"{reconstructed('{baseline}', '{ec_sequence}', 'ec')}.run_id",
    log:
        "logs/ec/baselines/reconstruct_{baseline}_{ec_sequence}.log",
    benchmark:
        "logs/bench/ec/reconstruct_{baseline}_{ec_sequence}.tsv"


use rule reconstructed_features as ec_reconstructed_features with:
    input:
        model=image_extractor("{extractor}"),
        reconstructions=lambda w: [reconstructed(w.baseline, s, "ec") for s in EC_TEST],
        pairs=EC_PAIRS,
        sequences=[ec_rectified(s) for s in EC_TEST],
    output:
        store=EC_RECONSTRUCTED_FEATURES,
        run_id=f"{EC_RECONSTRUCTED_FEATURES}.run_id",
    params:
        cfg=lambda w: ec_params_json("evaluation"),
    log:
        "logs/ec/evaluate/reconstructed_features_{extractor}_{baseline}.log",
    benchmark:
        "logs/bench/ec/reconstructed_features_{extractor}_{baseline}.tsv"


use rule rpe_baseline as ec_rpe_baseline with:
    input:
        model=image_extractor("{extractor}"),
        images=EC_IMAGE_FEATURES,
        reconstructed=EC_RECONSTRUCTED_FEATURES,
        pairs=EC_PAIRS,
        sequences=[ec_rectified(s) for s in EC_TEST],
    output:
        **eval_outputs("rpe", "{baseline}_{matcher}", "ec"),
    params:
        cfg=lambda w: ec_params_json("evaluation"),
        infer_dt_ms=EC_DT_MS,
        matcher="",
    wildcard_constraints:
        matcher="mnn",  # Table 3 is MNN only: no LightGlue is trained on EC
    log:
        "logs/ec/evaluate/rpe_{extractor}_{baseline}_{matcher}.log",
    benchmark:
        "logs/bench/ec/rpe_{extractor}_{baseline}_{matcher}.tsv"


use rule similarity_baseline as ec_similarity_baseline with:
    input:
        model=image_extractor("{extractor}"),
        images=EC_IMAGE_FEATURES,
        reconstructed=EC_RECONSTRUCTED_FEATURES,
        sequences=[ec_rectified(s) for s in EC_TEST],
    output:
        **eval_outputs("similarity", "{baseline}_mnn", "ec"),
    params:
        cfg=lambda w: ec_params_json("evaluation"),
        infer_dt_ms=EC_DT_MS,
    log:
        "logs/ec/evaluate/similarity_{extractor}_{baseline}.log",
    benchmark:
        "logs/bench/ec/similarity_{extractor}_{baseline}.tsv"
