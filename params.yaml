# Parameters of every stage, one section per stage (dvc.yaml lists the keys each stage reads).

# The dataset the pipeline runs on: a key of `datasets`.
dataset: synthetic

# Where each dataset comes from and what the stages need to know about it.
#   format:        its reader: cornell, jacquard, or frames (a folder of your own labelled frames)
#   objects:       for a Cornell folder without z.txt, a file that says which object each frame shows
#   source:        synthetic (generated here, in the Cornell layout; options under `synthetic:`, the
#                  fields of maskgd.data.synthetic.SyntheticConfig), path (a local folder or zip/tar
#                  archive you already have) or url (files: [{url, sha256}], archives extracted)
#   masks:         auto (the automatic labeller) or shipped (the dataset's own masks where it has them)
#   depth_range_m: near and far depth, in metres, that RGD input scales to 0-255
#   crop:          side in pixels of the centre crop every image is cut to (null: the largest
#                  centred square); a fixed geometry, never placed by labels
datasets:
  synthetic:
    format: cornell
    source: synthetic
    synthetic:
      images: 500
      images_per_object: 5
      seed: 0
      # Table families training scenes are drawn from (maskgd.data.synthetic.BACKGROUND_FAMILIES);
      # split.background_shift holds out another for Table III.
      backgrounds: [plain, wood, fabric, tiles, clutter, photo]
      tables_per_family: 8
      workers: 2
    masks: auto
    depth_range_m: [0.5, 1.2]
    crop: 320
  jacquard_samples:
    format: jacquard
    source: path
    path: ../shared/realdata/jacquard_samples_SteveHao74_ggcnn_shahao/Jacquard_Samples
    masks: shipped
    depth_range_m: [1.2, 1.6]
    crop: null
  # The 61 official Cornell frames beside the repository, for fine-tuning (docs/training.md): no z.txt
  # comes with them, so objects (a grouping file, maskgd.data.grouping) gives each frame its object.
  cornell_frames:
    format: cornell
    source: path
    path: ../shared/realdata/cornell_01_XiongCaiyu_Tensorrt-robotic-grasping
    objects: data/real_frames/cornell_01_objects.csv
    masks: auto
    depth_range_m: [0.5, 1.2]
    crop: 320
  cornell:
    format: cornell
    source: path
    path: ~/datasets/cornell  # the Cornell archive's folder (01..10) or the archive itself
    masks: auto
    depth_range_m: [0.5, 1.2]
    crop: 320

download:
  on_corrupt: stop  # stop: any undecodable sample stops the stage; skip: list it in the manifest
  workers: 2        # processes that decode every sample to check it

mask_label:
  height_m: 0.005             # metres above the fitted table surface that count as object
  band: 4                     # pixels each side of the depth/background edge that GrabCut decides
  region_margin: 40           # pixels around the grasps' hull where the object may be
  work_size: 384              # GrabCut's working resolution: the longer side, in pixels
  grabcut_iterations: 3       # GrabCut passes, 1 or more
  smoothing: 5                # side in pixels of the opening-and-closing kernel that cleans the mask
  max_area: 0.333             # 0-1: a mask covering more of the frame is the table, not an object (confidence 0)
  confidence_threshold: 0.6   # 0-1; automatic masks below this are flagged and kept out of training
  workers: 2

split:
  protocol: joint       # joint (one model, image- and object-wise tests), image_wise or object_wise
  folds: 5              # 4:1; k-fold cross-validation: dvc exp run -S split.fold=1 ... 4
  fold: 0               # the fold that tests, 0 .. folds - 1
  val_fraction: 0.15    # share of the training ids (whole objects where the split is object-wise) that validate
  seed: 0
  background_shift: stone  # synthetic data: the test scenes again on this held-out table family (null: none)
  multi_object_scenes: 30  # synthetic data: scenes of 2-5 test objects, each one a target in turn (0: none)

augment:
  size: 160             # side in pixels of the square view the dataset's crop is resized to
  input: rgb            # rgb, or rgd (blue replaced by depth; measured, not taken: docs/benchmarks.md)
  copies: 3             # views per training image: the plain one and copies - 1 augmented
  seed: 0
  use_flagged: false    # train on masks the labeller flagged as doubtful
  # A target larger (square root of its mask's area) than this quantile of the training views' objects
  # is framed again wider by the deployed pipeline, so the detector sees it at a scale it learned
  # (null: never); chosen on the other world and the Cornell validation frames (docs/benchmarks.md).
  largest_object_quantile: 0.9
  workers: 2
  augmentation:
    rotate: 180         # degrees, either way
    translate_px: 50    # source pixels, either way
    scale: [1.0, 1.0]   # range of zoom factors ([1.0, 1.0]: none)
    brightness: 0.2     # fractions, either way
    contrast: 0.2
    flip: false         # mirror at random

# Lightning's Trainer settings for both training stages: scale out with devices / strategy (ddp) /
# num_nodes; on a GPU, accelerator: gpu.
trainer:
  accelerator: cpu
  devices: 1
  strategy: auto
  num_nodes: 1
  # auto, bf16-mixed or 32-true. auto: bf16 autocast where the machine runs bf16 natively (a CPU with
  # AVX512-BF16 or AMX, most GPUs), float32 elsewhere. metrics/train_*.json say which a training used:
  # the two give different weights.
  precision: auto

train_segmenter:
  model:
    encoder: vgg16          # the paper's; vgg11 is lighter
    width: 0.25             # channel multiplier; 1.0 (with pretrained: imagenet) is the paper's
    decoder_channels: [8, 16, 32, 64]  # channels of the four decoder levels, finest first
    deep_supervision: false
    pretrained: none        # none, imagenet (torchvision's cache), or a path to a state dict
    input_size: 96          # pixels: run at this size and up-sample the mask (null: the view's size)
    # rgbh: RGB and the height above the table surface, from depth (objects stand on the table, whatever
    # it looks like); rgbht: and the table channel, how far each colour is from the view's outer band's
    # (what depth loses of thin and dark objects still differs in colour; chosen on the other world and
    # the Cornell validation frames, docs/benchmarks.md); rgb: colours only, for cameras without depth.
    inputs: rgbht
    # rgbh, rgbht: the share of training views (0-1) that read a blank height channel, drawn anew each epoch,
    # so that the segmenter also learns a colour camera's views (given no depth, it is given a blank
    # one). 0.3 was measured on validation data and not taken: it cost the views with depth more than
    # it gave those without (docs/benchmarks.md).
    height_dropout: 0.0
  # Changes of look (masks unchanged) on every training view, drawn anew each epoch: what a table
  # family, light or camera the segmenter never saw may do (maskgd.augment.AppearanceConfig). hue in
  # degrees; saturation, brightness and contrast fractions, gamma a fraction around 1, all either
  # way; blur, noise, jpeg and grey the chances (0-1) of each. All 0: no change (measured: worse
  # masks of new objects, the Cornell validation frames alike; docs/benchmarks.md).
  appearance:
    hue: 40           # degrees, either way
    saturation: 0.3
    brightness: 0.3
    contrast: 0.3
    gamma: 0.3
    blur: 0.3         # chances
    noise: 0.3
    jpeg: 0.2
    grey: 0.1
  # Fine-tuning: start from a registered version (models:/maskgd-segmenter@champion,
  # models:/maskgd-segmenter/3) or a checkpoint (a .ckpt, or a folder holding best.ckpt); none: from
  # scratch. The resolve_parents stage fixes an alias to its version (profiles/finetune.yaml).
  init_from: none
  freeze_epochs: 0        # the encoder stays frozen for the first N epochs (fine-tuning)
  # Passes over the training views.
  max_epochs: 8
  # The weights kept, as train_grasp.keep: the last epoch's, or the epoch best on the validation
  # views' IoU (best). On the other world the last did better (docs/benchmarks.md).
  keep: last
  batch_size: 8           # views per optimiser step
  lr: 0.003
  weight_decay: 0.0001
  seed: 0
  num_workers: 0

segment:
  batch_size: 32

# Both grasp stages (Mask-GD's and the whole-image baseline) train the same detector the same way.
train_grasp:
  model:
    depth: 18                     # ResNet depth: 18, 34, 50 or 101 (the paper's)
    width: 0.75                   # the ResNet's channel multiplier; 1.0 (with pretrained: imagenet) is the paper's
    pretrained: none              # none, imagenet (torchvision's cache), or a path to a state dict
    angle_bins: 19
    image_size: 160               # the detector's input side in pixels (the view is resized to it; 160: as it is)
    anchor_sizes: [10, 20, 40]    # 3 scales, in detector-input pixels ...
    aspect_ratios: [0.25, 0.5, 1.0]  # ... x 3 aspect ratios (height / width)
    rpn_batch_size_per_image: 128  # anchors sampled per image for the proposal network's loss
    # Anchors into the proposal network's NMS, in training and at test time (torchvision's: 2,000, 1,000),
    # then the proposals it keeps for the heads, in training and at test time.
    rpn_pre_nms_top_n_train: 1000
    rpn_pre_nms_top_n_test: 1000
    rpn_post_nms_top_n_train: 300
    # Each test-time proposal is a candidate top-1; fewer are faster and leave fewer spurious ones.
    rpn_post_nms_top_n_test: 10
    sampled_rois: 8               # RoIs per image through layer4 in training: a step's main cost
    roi_sampling_ratio: 1         # RoIAlign samples per bin and axis, 1 or more
    positive_fraction: 0.5        # 0-1: of them at most this share grasps, the rest background
    nms_thresh: 0.3               # 0-1: a detection overlapping a better one by more (IoU) is dropped
    detections_per_img: 10        # detections kept per view, best first
    # The credibility rule (maskgd.models.detector.CredibleGraspHeads). proposal: a proposal is scored
    # by its chance of being a grasp at all, at its likeliest angle; angle_class (the paper's): each
    # angle class alone must beat the background, which none does where every angle grasps (a disc).
    scoring: proposal
  whiten_training_with: labels    # labels (labelled masks) or predicted (the segmenter's)
  # Changes of look of each training view, before it is whitened (the background stays pure white),
  # drawn anew each epoch: the keys of train_segmenter.appearance. All 0: none. The segmenter's values
  # were measured for both detectors on validation data and not taken (docs/benchmarks.md).
  appearance: {hue: 0, saturation: 0, brightness: 0, contrast: 0, gamma: 0, blur: 0, noise: 0, jpeg: 0, grey: 0}
  # Fine-tuning, per detector: as train_segmenter.init_from (models:/maskgd-grasp@champion,
  # models:/maskgd-grasp-whole-image/2, a checkpoint); the backbone frozen for the first N epochs.
  init_from:
    maskgd: none
    whole_image: none
  freeze_epochs: 0
  # What of each detector trains: all (the backbone after freeze_epochs), heads (the backbone frozen
  # throughout) or none (no epoch: its init_from as it is; the fine-tuning profile's choice for both).
  trainable:
    maskgd: all
    whole_image: all
  loss_weights: {loss_objectness: 1.0, loss_rpn_box_reg: 1.0, loss_classifier: 1.0, loss_box_reg: 1.0}
  optimizer: adamw
  lr: 0.001
  warmup_steps: 50                # optimiser steps of linear learning-rate warm-up
  weight_decay: 0.0001
  max_epochs: 3
  val_check_interval: 1.0         # validations (and checkpoints) an epoch: 0.5 for two
  # The weights kept: the last epoch's (the learning rate has decayed to zero there), or the epoch
  # best on the validation views (best). On the other world the last did better (docs/benchmarks.md).
  keep: last
  # Views per optimiser step: 8 against 4 chosen on the Cornell validation frames and another world,
  # over five draws of the world (docs/benchmarks.md).
  batch_size: 8
  seed: 0
  num_workers: 0

evaluate:
  overlays: 4          # best and worst test images drawn, per test
  # 1-4: both detectors, and the registered pipeline, look at each view in this many quarter turns
  # and keep the grasp the turns agree on (maskgd.models.turns); each look is one more detector pass.
  # 1: one look.
  turns: 1
  # Mask-GD's detections re-scored by how well each opening fits the stretch of its object's mask
  # the fingers would close on (maskgd.models.opening): a detection loses weight x |log(w / needed)|
  # (capped at 1); weight >= 0, 0: no check. finger_margin: the fingers' room beyond the object in view
  # pixels (the synthetic gripper's 6 at the 640 x 480 frame); jaw_share, in (0, 1]: the middle share
  # of the jaw the stretch is judged over. Off: its rule is the synthetic labeller's own, and on the
  # Cornell validation objects' frames (which it did not write) 0.2 gained 12 against 11 of 20, not a
  # shown gain (docs/benchmarks.md).
  opening_check:
    weight: 0.0
    finger_margin: 3
    jaw_share: 0.5
  latency_images: 30   # images timed at batch 1, after a warm-up
  seed: 0              # of the bootstrap intervals (over test images)
  heuristic:           # the principal-axis baseline's fixed rectangle, in view pixels
    opening: 25
    jaw: 12
  # Zero-shot check on sets of real frames that no stage trains on ([]: none; an absent folder is
  # skipped with the reason), each a block of metrics/evaluate.json by its name. format: the folder's
  # reader; crop: the side of the frame's centred square that shows what the training crop showed, so
  # objects come at the scale the models learned (see maskgd predict --crop). objects: for a folder
  # that does not say which object a frame shows, a grouping file (maskgd.data.grouping), and role:
  # the objects whose frames the set reports.
  real_frames:
    - name: jacquard
      path: ../shared/realdata/jacquard_samples_SteveHao74_ggcnn_shahao/Jacquard_Samples
      format: jacquard
      crop: 1024
    - name: cornell        # the official frames, without true masks: no true-mask rows, no IoU
      path: ../shared/realdata/cornell_01_XiongCaiyu_Tensorrt-robotic-grasping
      format: cornell
      crop: 320
      objects: data/real_frames/cornell_01_objects.csv   # grouped by eye: no z.txt comes with them
      role: test           # the frames this set reports; the file's validation objects are kept apart for choices
