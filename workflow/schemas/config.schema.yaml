$schema: "http://json-schema.org/draft-07/schema#"
description: einexus configuration, after the chosen preset has been merged in
# names.X (an item of a list, or a key) stands for the names of einexus.names.X (einexus.config.load_schema)
type: object
additionalProperties: false
required: [preset, seed, mlflow, mvsec, download, synthetic, benchmark, extractors, lfd, lightglue, evaluation,
           baselines, inference_time, evimo2, claims, diagnostics, execution]
definitions:
  extractor_weights:
    type: object
    additionalProperties: false
    required: [weights]
    properties:
      weights: {type: [string, "null"], minLength: 1}
  extractor_training:
    type: object
    additionalProperties: false
    required: [steps, batch, crop, lr]
    properties:
      steps: {type: integer, minimum: 1}
      batch: {type: integer, minimum: 1}
      crop: {type: integer, minimum: 16, multipleOf: 8}
      lr: {type: number, exclusiveMinimum: 0}
  homography_ranges:
    type: object
    additionalProperties: false
    required: [max_rotation_deg, scale, max_perspective, max_translation]
    properties:
      max_rotation_deg: {type: number, minimum: 0, maximum: 180}
      scale: {type: array, minItems: 2, maxItems: 2, items: {type: number, exclusiveMinimum: 0}}
      max_perspective: {type: number, minimum: 0, exclusiveMaximum: 1}
      max_translation: {type: number, minimum: 0, maximum: 1}
  photometric_noise:
    type: object
    additionalProperties: false
    required: [brightness, contrast, noise_std]
    properties:
      brightness: {type: number, minimum: 0, maximum: 1}
      contrast: {type: number, minimum: 0, maximum: 2}
      noise_std: {type: number, minimum: 0, maximum: 1}
  extractor: {type: string, enum: [names.EXTRACTORS]}
  baseline: {type: string, enum: [names.BASELINES]}
  representation: {type: string, enum: [names.REPRESENTATION_NAMES]}
  losses: {type: string, enum: [score, desc, score+desc, feats+score+desc]}
  dt_ms: {type: integer, minimum: 1, maximum: 10000}
  per_kind_int:  # per student kind; an extractor's own entry overrides its kind's
    type: object
    additionalProperties: false
    required: [pooled, full_resolution]
    properties:
      pooled: {type: integer, minimum: 1}
      full_resolution: {type: integer, minimum: 1}
      names.EXTRACTORS: {type: integer, minimum: 1}
  student_width:
    type: object
    additionalProperties: false
    required: [stage_channels, detector_channels]
    properties:
      stage_channels: {type: array, minItems: 3, maxItems: 3, items: {type: integer, minimum: 1}}
      detector_channels: {type: integer, minimum: 1}
  student_dilations:  # EventExtractor's dilations: one pair per backbone stage, one per conv
    type: array
    minItems: 4
    maxItems: 4
    items: {type: array, minItems: 2, maxItems: 2, items: {type: integer, minimum: 1}}
  student_init: {type: string, enum: [random, teacher]}  # models.student_init.STUDENT_INITS
  precision: {type: string, enum: [names.PRECISIONS]}
  sequence_list:
    type: array
    minItems: 1
    items: {type: string, pattern: "^(indoor_flying|outdoor_day|outdoor_night)[0-9]+$"}
  simulator:
    type: object
    additionalProperties: false
    properties:
      contrast_pos: {type: number, minimum: 0.01, maximum: 2}
      contrast_neg: {type: number, minimum: 0.01, maximum: 2}
      contrast_mismatch: {type: number, minimum: 0, maximum: 0.5}
      refractory_s: {type: number, minimum: 0, maximum: 0.1}
      noise_rate_hz: {type: number, minimum: 0, maximum: 100}
      max_fraction: {type: number, exclusiveMinimum: 0, maximum: 1}
      step_quantile: {type: number, minimum: 0.5, maximum: 1}
      min_step_s: {type: number, exclusiveMinimum: 0, maximum: 0.1}
      max_step_s: {type: number, exclusiveMinimum: 0, maximum: 0.1}
  ec_sequence_list:
    type: array
    minItems: 1
    uniqueItems: true
    items: {type: string, pattern: "^[a-z][a-z0-9_]*$"}
  motion:
    type: object
    additionalProperties: false
    required: [speed, rotation_dps]
    properties:
      speed: {type: number, minimum: 0, maximum: 10}
      rotation_dps: {type: number, minimum: 0, maximum: 720}
  crop:
    type: object
    additionalProperties: false
    properties:
      t_start: {type: number, minimum: 0}
      t_end: {type: number, exclusiveMinimum: 0}
      top: {type: integer, minimum: 0}
      bottom: {type: integer, minimum: 0}
      left: {type: integer, minimum: 0}
      right: {type: integer, minimum: 0}
      event_margin: {type: number, minimum: 0}
properties:
  preset: {type: string, enum: [smoke, quick, paper]}
  seed: {type: integer, minimum: 0}
  presets: {type: object}
  execution:
    type: object
    additionalProperties: false
    required: [worker]
    properties:
      worker: {type: boolean}
  mlflow:
    type: object
    additionalProperties: false
    required: [tracking_uri, artifact_root]
    properties:
      tracking_uri: {type: string, minLength: 1}
      artifact_root: {type: string, minLength: 1}
  mvsec:
    type: object
    additionalProperties: false
    required: [source, raw_dir, url, checksums, train, test, crop]
    properties:
      source: {type: string, enum: [synthetic, real]}
      raw_dir: {type: string}
      url: {type: string, pattern: "^(https?|file)://"}
      checksums: {type: string, minLength: 1}
      train: {$ref: "#/definitions/sequence_list"}
      test: {$ref: "#/definitions/sequence_list"}
      crop:
        type: object
        additionalProperties: {$ref: "#/definitions/crop"}
  ec:
    type: object
    additionalProperties: false
    required: [source, raw_dir, url, checksums, train, test, crop, dt_ms, k, extractors, lfd_crop, synthetic]
    properties:
      source: {type: string, enum: [synthetic, real]}
      raw_dir: {type: string}
      url: {type: string, pattern: "^(https?|file)://"}
      checksums: {type: string, minLength: 1}
      train: {$ref: "#/definitions/ec_sequence_list"}
      test: {$ref: "#/definitions/ec_sequence_list"}
      crop:
        type: object
        additionalProperties: {$ref: "#/definitions/crop"}
      dt_ms: {$ref: "#/definitions/dt_ms"}
      k: {type: integer, minimum: 1}
      extractors:
        type: array
        minItems: 1
        uniqueItems: true
        items: {$ref: "#/definitions/extractor"}
      lfd_crop:
        oneOf:
          - {type: "null"}
          - {$ref: "#/definitions/per_kind_int"}
      synthetic:
        type: object
        additionalProperties: false
        required: [camera, duration_s, frame_rate, pose_rate, motion, num_boxes, exposure, gamma, frame_noise,
                   simulator]
        properties:
          camera:
            type: object
            additionalProperties: false
            required: [width, height, intrinsics, distortion]
            properties:
              width: {type: integer, minimum: 32, maximum: 4096}
              height: {type: integer, minimum: 24, maximum: 4096}
              intrinsics: {type: array, minItems: 4, maxItems: 4, items: {type: number, exclusiveMinimum: 0}}
              distortion: {type: array, minItems: 5, maxItems: 5, items: {type: number, minimum: -5, maximum: 5}}
          duration_s: {type: number, minimum: 1.0, maximum: 600}
          frame_rate: {type: number, minimum: 1, maximum: 1000}
          pose_rate: {type: number, minimum: 1, maximum: 10000}
          motion:
            type: object
            additionalProperties: false
            required: [rotation, translation, 6dof]
            properties:
              rotation: {$ref: "#/definitions/motion"}
              translation: {$ref: "#/definitions/motion"}
              6dof: {$ref: "#/definitions/motion"}
          num_boxes: {type: integer, minimum: 0, maximum: 64}
          exposure: {type: number, exclusiveMinimum: 0}
          gamma: {type: number, minimum: 0.5, maximum: 4}
          frame_noise: {type: number, minimum: 0}
          simulator: {$ref: "#/definitions/simulator"}
  evimo2:
    type: object
    additionalProperties: false
    required: [train, test, extractors, baseline, num_pairs, synthetic]
    properties:
      train: {$ref: "#/definitions/ec_sequence_list"}
      test: {$ref: "#/definitions/ec_sequence_list"}
      extractors:
        type: array
        minItems: 1
        uniqueItems: true
        items: {$ref: "#/definitions/extractor"}
      baseline: {type: string, enum: [names.TRAINABLE_BASELINES]}
      num_pairs: {type: integer, minimum: 1}
      synthetic:
        type: object
        additionalProperties: false
        required: [duration_s, rgb]
        properties:
          duration_s: {type: number, minimum: 1.0, maximum: 600}
          rgb:
            type: object
            additionalProperties: false
            required: [scale, hfov_deg, principal_offset, position_m, rotation_deg]
            properties:
              scale: {type: number, minimum: 1.0, maximum: 4.0}
              hfov_deg: {type: number, minimum: 20, maximum: 150}
              principal_offset: {type: array, minItems: 2, maxItems: 2, items: {type: number, minimum: -0.25, maximum: 0.25}}
              position_m: {type: array, minItems: 3, maxItems: 3, items: {type: number, minimum: -1, maximum: 1}}
              rotation_deg: {type: array, minItems: 3, maxItems: 3, items: {type: number, minimum: -30, maximum: 30}}
  download:
    type: object
    additionalProperties: false
    required: [mirror, retries]
    properties:
      mirror: {type: [string, "null"], minLength: 1}
      retries: {type: integer, minimum: 0, maximum: 20}
  synthetic:
    type: object
    additionalProperties: false
    required: [camera, duration_s, frame_rate, pose_rate, speed, rotation_dps, num_boxes, exposure, gamma,
               frame_noise, simulator]
    properties:
      camera:
        type: object
        additionalProperties: false
        required: [width, height, rectification_deg]
        properties:
          width: {type: integer, minimum: 32, maximum: 4096}
          height: {type: integer, minimum: 24, maximum: 4096}
          rectification_deg:
            type: array
            items: {type: number, minimum: -10, maximum: 10}
            minItems: 3
            maxItems: 3
      duration_s: {type: number, minimum: 1.0, maximum: 600}
      frame_rate: {type: number, minimum: 1, maximum: 1000}
      pose_rate: {type: number, minimum: 1, maximum: 10000}
      speed: {type: number, exclusiveMinimum: 0, maximum: 10}
      rotation_dps: {type: number, minimum: 0, maximum: 720}
      num_boxes: {type: integer, minimum: 0, maximum: 64}
      exposure: {type: number, exclusiveMinimum: 0}
      gamma: {type: number, minimum: 0.5, maximum: 4}
      frame_noise: {type: number, minimum: 0}
      simulator: {$ref: "#/definitions/simulator"}
  benchmark:
    type: object
    additionalProperties: false
    required: [mvsec, ec, figure_pairs]
    properties:
      figure_pairs: {type: integer, minimum: 1, maximum: 16}
      mvsec:
        type: object
        additionalProperties: false
        required: [pairs, num_pairs, max_offset, candidate_stride, overlap_min, overlap_max, overlap_stride,
                   reliability, train_pairs, train_overlap_min]
        properties:
          pairs: {type: string, enum: [generated, authors]}
          num_pairs: {type: integer, minimum: 1}
          max_offset: {type: integer, minimum: 2}
          candidate_stride: {type: integer, minimum: 1}
          overlap_min: {type: number, minimum: 0, maximum: 1}
          overlap_max: {type: number, minimum: 0, maximum: 1}
          overlap_stride: {type: integer, minimum: 1, maximum: 32}
          reliability:
            type: object
            additionalProperties: false
            required: [max_rotation_deg, max_translation_deg, min_inlier_ratio, num_matches]
            properties:
              max_rotation_deg: {type: number, exclusiveMinimum: 0}
              max_translation_deg: {type: number, exclusiveMinimum: 0}
              min_inlier_ratio: {type: number, minimum: 0, maximum: 1}
              num_matches: {type: integer, minimum: 8}
          train_pairs: {type: integer, minimum: 0}
          train_overlap_min: {type: number, minimum: 0, maximum: 1}
      ec:
        type: object
        additionalProperties: false
        required: [num_pairs, offset, edge_frames]
        properties:
          num_pairs: {type: integer, minimum: 1}
          offset: {type: array, minItems: 2, maxItems: 2, items: {type: integer, minimum: 1}}
          edge_frames: {type: integer, minimum: 0}
  extractors:
    type: object
    additionalProperties: false
    required: [device, names.EXTRACTORS, images, training, homography_eval]
    properties:
      device: {type: string, enum: [auto, cpu, cuda]}
      names.EXTRACTORS: {$ref: "#/definitions/extractor_weights"}
      images:
        type: object
        additionalProperties: false
        required: [train_photos, eval_photos, photo_max_side, frame_stride, eval_frame_fraction,
                   eval_frames_per_sequence]
        properties:
          train_photos: {type: array, items: {type: string, pattern: "^[a-z_]+$"}, uniqueItems: true}
          eval_photos: {type: array, items: {type: string, pattern: "^[a-z_]+$"}, uniqueItems: true}
          photo_max_side: {type: integer, minimum: 32}
          frame_stride: {type: integer, minimum: 1}
          eval_frame_fraction: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
          eval_frames_per_sequence: {type: integer, minimum: 0}
      training:
        type: object
        additionalProperties: false
        required: [names.TRAINABLE_EXTRACTORS, weight_decay, warmup_steps, temperature, keypoint_weight,
                   match_tolerance_px, frame_probability, checkpoint_every, log_every, homography, photometric]
        properties:
          names.TRAINABLE_EXTRACTORS: {$ref: "#/definitions/extractor_training"}
          weight_decay: {type: number, minimum: 0}
          warmup_steps: {type: integer, minimum: 0}
          temperature: {type: number, exclusiveMinimum: 0}
          keypoint_weight: {type: number, minimum: 0}
          match_tolerance_px: {type: number, minimum: 0.5, maximum: 3}
          frame_probability: {type: number, minimum: 0, maximum: 1}
          checkpoint_every: {type: integer, minimum: 1}
          log_every: {type: integer, minimum: 1}
          homography: {$ref: "#/definitions/homography_ranges"}
          photometric: {$ref: "#/definitions/photometric_noise"}
      homography_eval:
        type: object
        additionalProperties: false
        required: [num_pairs, height, width, k, border, nms_radius, thresholds, ransac_threshold_px,
                   random_init, homography, photometric]
        properties:
          num_pairs: {type: integer, minimum: 1}
          height: {type: integer, minimum: 32}
          width: {type: integer, minimum: 32}
          k: {type: integer, minimum: 1}
          border: {type: integer, minimum: 0}
          nms_radius: {type: integer, minimum: 0}
          thresholds: {type: array, minItems: 1, items: {type: number, exclusiveMinimum: 0}}
          ransac_threshold_px: {type: number, exclusiveMinimum: 0}
          random_init: {type: boolean}
          homography: {$ref: "#/definitions/homography_ranges"}
          photometric: {$ref: "#/definitions/photometric_noise"}
  lfd:
    type: object
    additionalProperties: false
    required: [representation, num_bins, dt_ms, losses, crop, views, rotation_deg, flips, frame_teacher,
               val_frames_per_sequence, teacher_batch, epochs, batch, lr, weight_decay, checkpoint_every, precision,
               student, ablations, curve]
    properties:
      representation: {$ref: "#/definitions/representation"}
      num_bins: {type: integer, minimum: 1, maximum: 64}
      dt_ms: {$ref: "#/definitions/dt_ms"}
      losses: {$ref: "#/definitions/losses"}
      crop: {$ref: "#/definitions/per_kind_int"}
      views: {$ref: "#/definitions/per_kind_int"}
      rotation_deg: {type: number, minimum: 0, maximum: 45}
      flips: {type: boolean}
      val_frames_per_sequence: {type: integer, minimum: 0}
      teacher_batch: {type: integer, minimum: 1}
      epochs: {type: integer, minimum: 1}
      batch: {type: integer, minimum: 1}
      lr: {type: number, exclusiveMinimum: 0}
      weight_decay: {type: number, minimum: 0}
      checkpoint_every: {type: integer, minimum: 1}
      precision:  # float32 | bfloat16 for every extractor, or per extractor (extractors not listed: float32)
        oneOf:
          - {$ref: "#/definitions/precision"}
          - type: object
            additionalProperties: false
            properties:
              names.EXTRACTORS: {$ref: "#/definitions/precision"}
      frame_teacher:  # extractor -> crops cut from each whole-frame teacher pass; others: the teacher sees crops
        type: object
        additionalProperties: false
        properties:
          names.EXTRACTORS: {type: integer, minimum: 1}
      student:
        type: object
        additionalProperties: false
        required: [init, finetune_lr, pooled, full_resolution, dilations]
        properties:
          init:  # random | teacher for every extractor, or per extractor (extractors not listed: random)
            oneOf:
              - {$ref: "#/definitions/student_init"}
              - type: object
                additionalProperties: false
                properties:
                  names.EXTRACTORS: {$ref: "#/definitions/student_init"}
          finetune_lr: {type: number, exclusiveMinimum: 0}  # a teacher-initialised student's (lfd.lr: from scratch)
          pooled: {$ref: "#/definitions/student_width"}
          full_resolution: {$ref: "#/definitions/student_width"}
          dilations:  # extractor -> its student's dilations; extractors not listed have none
            type: object
            additionalProperties: false
            properties:
              names.EXTRACTORS: {$ref: "#/definitions/student_dilations"}
      ablations:
        type: object
        additionalProperties: false
        required: [extractor, representations, losses, dt_ms]
        properties:
          extractor: {$ref: "#/definitions/extractor"}
          representations: {type: array, minItems: 1, uniqueItems: true, items: {$ref: "#/definitions/representation"}}
          losses: {type: array, minItems: 1, uniqueItems: true, items: {$ref: "#/definitions/losses"}}
          dt_ms: {type: array, minItems: 1, uniqueItems: true, items: {$ref: "#/definitions/dt_ms"}}
      curve:  # results/figure_lfd_steps: no student of the tables reads it
        type: object
        additionalProperties: false
        required: [every, num_pairs]
        properties:
          every: {type: integer, minimum: 1}
          num_pairs: {type: integer, minimum: 1}
  lightglue:
    type: object
    additionalProperties: false
    required: [k, num_pairs, val_pairs, frame_stride, steps, batch, lr, checkpoint_every, val_every, official,
               finetune, figure_extractor, curve]
    properties:
      k: {type: integer, minimum: 1}
      num_pairs: {type: integer, minimum: 1}
      val_pairs: {type: integer, minimum: 1}
      frame_stride: {type: integer, minimum: 1}
      steps: {type: integer, minimum: 1}
      batch: {type: integer, minimum: 1}
      lr: {type: number, exclusiveMinimum: 0}
      checkpoint_every: {type: integer, minimum: 1}
      val_every: {type: integer, minimum: 1}
      official:
        type: object
        additionalProperties: false
        properties:
          names.EXTRACTORS: {type: [string, "null"], minLength: 1}
      finetune: {type: array, uniqueItems: true, items: {$ref: "#/definitions/extractor"}}
      figure_extractor: {$ref: "#/definitions/extractor"}
      curve:
        type: object
        additionalProperties: false
        required: [extractor, init, steps, every, num_pairs]
        properties:
          extractor: {$ref: "#/definitions/extractor"}
          init: {type: string, enum: [names.TRAINED_LIGHTGLUE_INITS]}
          steps: {type: integer, minimum: 1}
          every: {type: integer, minimum: 1}
          num_pairs: {type: integer, minimum: 1}
  evaluation:
    type: object
    additionalProperties: false
    required: [k, border, nms_radius, matcher, min_matches, count_failures, event_mask_quirk, similarity,
               nms_topk]
    properties:
      k: {type: integer, minimum: 1}
      border: {type: integer, minimum: 0}
      nms_radius: {type: integer, minimum: 0}
      matcher:
        type: object
        additionalProperties: false
        required: [dual_softmax, temperature, threshold]
        properties:
          dual_softmax: {type: boolean}
          temperature: {type: number, exclusiveMinimum: 0}
          threshold: {type: number, minimum: 0}
      min_matches: {type: integer, minimum: 5}
      count_failures: {type: boolean}
      event_mask_quirk: {type: boolean}
      similarity:
        type: object
        additionalProperties: false
        required: [num_frames, infer_dt_ms]
        properties:
          num_frames: {type: integer, minimum: 1}
          infer_dt_ms: {type: array, minItems: 1, uniqueItems: true, items: {$ref: "#/definitions/dt_ms"}}
      nms_topk:
        type: object
        additionalProperties: false
        required: [extractor, nms_radii, top_k, num_pairs, num_frames]
        properties:
          extractor: {$ref: "#/definitions/extractor"}
          nms_radii: {type: array, minItems: 1, uniqueItems: true, items: {type: integer, minimum: 0}}
          top_k: {type: array, minItems: 1, uniqueItems: true, items: {type: integer, minimum: 1}}
          num_pairs: {type: integer, minimum: 1}
          num_frames: {type: integer, minimum: 1}
  baselines:
    type: object
    additionalProperties: false
    required: [methods, num_bins, weights, firenet, training, figure_frames]
    properties:
      methods: {type: array, uniqueItems: true, items: {$ref: "#/definitions/baseline"}}
      num_bins: {type: integer, minimum: 1}
      weights:
        type: object
        additionalProperties: false
        required: [names.BASELINES]
        properties:
          names.TRAINABLE_BASELINES: {type: [string, "null"], minLength: 1, not: {const: download}}
          firenet: {type: [string, "null"], minLength: 1}  # download: baselines.firenet's release
      firenet:
        type: object
        additionalProperties: false
        required: [url, sha256]
        properties:
          url: {type: string, pattern: "^https?://"}
          sha256: {type: string, pattern: "^[0-9a-f]{64}$"}
      training:
        type: object
        additionalProperties: false
        required: [steps, batch, crop, sequence_length, lr, temporal_weight, checkpoint_every]
        properties:
          steps: {type: integer, minimum: 1}
          batch: {type: integer, minimum: 1}
          crop: {type: integer, minimum: 16, multipleOf: 8}
          sequence_length: {type: integer, minimum: 2}
          lr: {type: number, exclusiveMinimum: 0}
          temporal_weight: {type: number, minimum: 0}
          checkpoint_every: {type: integer, minimum: 1}
      figure_frames: {type: integer, minimum: 1}
  claims:
    type: object
    additionalProperties: false
    required: [bootstrap]
    properties:
      bootstrap: {type: integer, minimum: 100}
  diagnostics:
    type: object
    additionalProperties: false
    required: [extractors, num_pairs]
    properties:
      extractors: {type: array, uniqueItems: true, items: {$ref: "#/definitions/extractor"}}
      num_pairs: {type: integer, minimum: 1}
  inference_time:
    type: object
    additionalProperties: false
    required: [num_pairs, warmup, repeats, baselines]
    properties:
      num_pairs: {type: integer, minimum: 1}
      warmup: {type: integer, minimum: 0}
      repeats: {type: integer, minimum: 1}
      baselines:
        type: object
        additionalProperties: false
        required: [names.BASELINES]
        properties:
          names.BASELINES: {$ref: "#/definitions/extractor"}
