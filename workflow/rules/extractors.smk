# Image extractors E_I: official weights imported from a local file, DISK's bundled weights, or weights the
# workflow trains itself (SuperPoint, SiLK); each with its homography MMA beside SIFT and ORB.


rule image_extractor:
    input:
        frames=[rectified(s) for s in MVSEC_TRAIN],
        official=lambda w: official_weights(w.extractor),
    output:
        model="models/image/{extractor}.pt",
        report="results/extractors/{extractor}_homography.csv",
        run_id="models/image/{extractor}.pt.run_id",
    params:
        cfg=lambda w: extractor_params_json(w.extractor),
        checkpoint="models/image/{extractor}.ckpt",
    log:
        "logs/extractors/image_extractor_{extractor}.log",
    benchmark:
        "logs/bench/image_extractor_{extractor}.tsv"
    threads: 1
    shell:
        "einexus --threads {threads} image-extractor --params {params.cfg:q} --extractor {wildcards.extractor}"
        " --frames {input.frames} --out {output.model} --report {output.report}"
        " --checkpoint {params.checkpoint} --run-id {output.run_id} &> {log}"
