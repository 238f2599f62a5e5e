plots:
  - plots/accuracy_vs_jaccard_threshold.csv:
      x: threshold
      y: [maskgd_image_wise, whole_image_image_wise, maskgd_object_wise, whole_image_object_wise]
      title: Top-1 accuracy against the Jaccard threshold (angle < 30)
  - plots/accuracy_vs_angle_threshold.csv:
      x: threshold
      y: [maskgd_image_wise, whole_image_image_wise, maskgd_object_wise, whole_image_object_wise]
      title: Top-1 accuracy against the angle threshold (Jaccard > 0.25)
  - plots/angle_confusion.csv:
      template: confusion
      x: actual
      y: predicted
      title: Angle bins, Mask-GD's top-1 against the truth it overlaps most

stages:
  download:
    cmd: python pipelines/download.py
    deps:
      - pipelines/download.py
      - pipelines/common.py
      - src/maskgd/data
      - src/maskgd/grasp.py
      - src/maskgd/gripper.py  # the synthetic labeller's finger geometry
      - src/maskgd/lineage.py
      - src/maskgd/metrics.py  # the synthetic labeller's negatives, matched against its positives
      - src/maskgd/parallel.py
      - data/real_frames  # object groupings a dataset entry may name (objects)
    params:
      - dataset
      - datasets.${dataset}
      - download
    outs:
      - data/raw/${dataset}
      - data/raw/${dataset}.manifest.json:
          cache: false

  mask_label:
    cmd: python pipelines/mask_label.py
    deps:
      - pipelines/mask_label.py
      - pipelines/common.py
      - src/maskgd/data
      - src/maskgd/grasp.py
      - src/maskgd/labeller.py
      - src/maskgd/lineage.py
      - src/maskgd/masks.py  # GrabCut, which the labeller runs
      - src/maskgd/parallel.py
      - src/maskgd/table.py  # the table surface the labeller and the height channel stand on
      - data/raw/${dataset}
    params:
      - datasets.${dataset}.masks
      - mask_label
    outs:
      - data/masks/${dataset}
    metrics:
      - metrics/mask_label.json:
          cache: false

  split:
    cmd: python pipelines/split.py
    deps:
      - pipelines/split.py
      - pipelines/common.py
      - src/maskgd/data
      - src/maskgd/grasp.py
      - src/maskgd/gripper.py
      - src/maskgd/lineage.py
      - src/maskgd/metrics.py
      - src/maskgd/parallel.py
      - src/maskgd/splits.py
      - data/raw/${dataset}
      - data/masks/${dataset}
    params:
      - split
    outs:
      - data/splits/${dataset}

  augment:
    cmd: python pipelines/augment.py
    deps:
      - pipelines/augment.py
      - pipelines/common.py
      - src/maskgd/augment.py
      - src/maskgd/data
      - src/maskgd/grasp.py
      - src/maskgd/lineage.py
      - src/maskgd/parallel.py
      - src/maskgd/splits.py
      - data/raw/${dataset}
      - data/masks/${dataset}
      - data/splits/${dataset}
    params:
      - datasets.${dataset}.depth_range_m
      - datasets.${dataset}.crop
      - augment
    outs:
      - data/prepared/${dataset}

  # What the training stages start from (init_from). An alias can move under an unchanged
  # params.yaml, so this runs on every repro (seconds); a training stage re-runs only when its
  # resolved parent changed.
  resolve_parents:
    cmd: python pipelines/resolve_parents.py
    always_changed: true
    deps:
      - pipelines/resolve_parents.py
      - pipelines/common.py
      - src/maskgd/lineage.py
    params:
      - train_segmenter.init_from
      - train_grasp.init_from
    outs:
      - models/parents/segmenter.json:
          cache: false
      - models/parents/grasp.json:
          cache: false
      - models/parents/grasp_whole_image.json:
          cache: false

  train_segmenter:
    cmd: python pipelines/train_segmenter.py
    deps:
      - pipelines/train_segmenter.py
      - pipelines/common.py
      - models/parents/segmenter.json
      - src/maskgd/augment.py
      - src/maskgd/data
      - src/maskgd/grasp.py
      - src/maskgd/lineage.py
      - src/maskgd/masks.py
      - src/maskgd/models/__init__.py
      - src/maskgd/models/segmenter.py
      - src/maskgd/models/weights.py
      - src/maskgd/overlays.py
      - src/maskgd/parallel.py
      - src/maskgd/prediction.py
      - src/maskgd/segment.py
      - src/maskgd/table.py  # the table surface the labeller and the height channel stand on
      - src/maskgd/tracking.py
      - src/maskgd/training
      - data/prepared/${dataset}
    params:
      - trainer
      - train_segmenter
    outs:
      # persist: an interrupted run resumes from last.ckpt (the fingerprint inside says whether it may)
      - models/segmenter:
          persist: true
    metrics:
      - metrics/train_segmenter.json:
          cache: false

  segment:
    cmd: python pipelines/segment.py
    deps:
      - pipelines/segment.py
      - pipelines/common.py
      - src/maskgd/augment.py
      - src/maskgd/data
      - src/maskgd/grasp.py
      - src/maskgd/lineage.py
      - src/maskgd/masks.py
      - src/maskgd/models/__init__.py
      - src/maskgd/models/segmenter.py
      - src/maskgd/models/weights.py
      - src/maskgd/overlays.py
      - src/maskgd/parallel.py
      - src/maskgd/prediction.py
      - src/maskgd/segment.py
      - src/maskgd/table.py  # the table surface the labeller and the height channel stand on
      - src/maskgd/training
      - models/segmenter
      - data/prepared/${dataset}
    params:
      - segment
      - train_grasp.whiten_training_with
    outs:
      - data/segmented/${dataset}
    metrics:
      - metrics/segment.json:
          cache: false

  train_grasp:
    cmd: python pipelines/train_grasp.py maskgd
    deps:
      - pipelines/train_grasp.py
      - pipelines/common.py
      - models/parents/grasp.json
      - src/maskgd/augment.py
      - src/maskgd/data
      - src/maskgd/grasp.py
      - src/maskgd/lineage.py
      - src/maskgd/masks.py
      - src/maskgd/metrics.py
      - src/maskgd/models/__init__.py
      - src/maskgd/models/detector.py
      - src/maskgd/models/weights.py
      - src/maskgd/overlays.py
      - src/maskgd/parallel.py
      - src/maskgd/prediction.py  # the detector's ScoredGrasp
      - src/maskgd/tracking.py
      - src/maskgd/training
      - data/prepared/${dataset}
      - data/segmented/${dataset}
    params:
      - trainer
      - train_grasp
    outs:
      - models/grasp:
          persist: true
    metrics:
      - metrics/train_grasp_maskgd.json:
          cache: false

  train_grasp_whole_image:
    cmd: python pipelines/train_grasp.py whole_image
    deps:
      - pipelines/train_grasp.py
      - pipelines/common.py
      - models/parents/grasp_whole_image.json
      - src/maskgd/augment.py
      - src/maskgd/data
      - src/maskgd/grasp.py
      - src/maskgd/lineage.py
      - src/maskgd/masks.py
      - src/maskgd/metrics.py
      - src/maskgd/models/__init__.py
      - src/maskgd/models/detector.py
      - src/maskgd/models/weights.py
      - src/maskgd/overlays.py
      - src/maskgd/parallel.py
      - src/maskgd/prediction.py  # the detector's ScoredGrasp
      - src/maskgd/tracking.py
      - src/maskgd/training
      - data/prepared/${dataset}
    params:
      - trainer
      - train_grasp
    outs:
      - models/grasp_whole_image:
          persist: true
    metrics:
      - metrics/train_grasp_whole_image.json:
          cache: false

  evaluate:
    cmd: python pipelines/evaluate.py
    deps:
      - pipelines/evaluate.py
      - pipelines/common.py
      - src/maskgd/augment.py
      - src/maskgd/baselines.py
      - src/maskgd/data
      - src/maskgd/evaluation
      - src/maskgd/grasp.py
      - src/maskgd/gripper.py
      - src/maskgd/lineage.py
      - src/maskgd/masks.py
      - src/maskgd/metrics.py
      - src/maskgd/models
      - src/maskgd/overlays.py
      - src/maskgd/parallel.py
      - src/maskgd/pipeline.py
      - src/maskgd/prediction.py
      - src/maskgd/registry.py
      - src/maskgd/segment.py  # real frames: the segmenter's input and its height channel
      - src/maskgd/served_model.py
      - src/maskgd/serving.py
      - src/maskgd/table.py
      - src/maskgd/tracking.py
      - src/maskgd/training
      - models/segmenter
      - models/grasp
      - models/grasp_whole_image
      - data/raw/${dataset}
      - data/splits/${dataset}
      - data/prepared/${dataset}
      - data/segmented/${dataset}
      - data/real_frames
    params:
      - evaluate
      - split
      - datasets.${dataset}
      - train_grasp.model.detections_per_img
    outs:
      - reports/overlays
      - plots/accuracy_vs_jaccard_threshold.csv:
          cache: false
      - plots/accuracy_vs_angle_threshold.csv:
          cache: false
      - plots/angle_confusion.csv:
          cache: false
      - reports/evaluation.md:
          cache: false
      - reports/promotion.json:
          cache: false
    metrics:
      - metrics/evaluate.json:
          cache: false
