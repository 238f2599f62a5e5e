# Parameters of every stage, one section per stage (dvc.yaml lists the keys each stage reads).

# The dataset the pipeline runs on: a key of `datasets`.
dataset: synthetic

# Where each dataset comes from and what the stages need to know about it.
#   format:        its reader, cornell or jacquard
#   source:        synthetic (generated here, in the Cornell layout; options under `synthetic:`, the
#                  fields of maskgd.data.synthetic.SyntheticConfig), path (a local folder or zip/tar
#                  archive you already have) or url (files: [{url, sha256}], archives extracted)
#   masks:         auto (the automatic labeller) or shipped (the dataset's own masks where it has them)
#   depth_range_m: near and far depth that RGD input scales to 0-255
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
      background: plain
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
  cornell:
    format: cornell
    source: path
    path: ~/datasets/cornell  # the Cornell archive's folder (01..10) or the archive itself
    masks: auto
    depth_range_m: [0.5, 1.2]
    crop: 320

download:
  on_corrupt: stop  # stop: any undecodable sample stops the stage; skip: list it in the manifest

mask_label:
  height_m: 0.005             # above the table plane: the object
  band: 4                     # pixels each side of the depth/background edge that GrabCut decides
  region_margin: 40           # pixels around the grasps' hull where the object may be
  work_size: 384              # GrabCut's working resolution (longer side)
  grabcut_iterations: 3
  smoothing: 5
  confidence_threshold: 0.6   # automatic masks below this are flagged and kept out of training
  workers: 2

split:
  protocol: joint       # joint (one model, image- and object-wise tests), image_wise or object_wise
  folds: 5              # 4:1; k-fold cross-validation: dvc exp run -S split.fold=1 ... 4
  fold: 0
  val_fraction: 0.1
  seed: 0
  background_shift: true  # synthetic data: the test scenes again on the other background family

augment:
  size: 160             # side of the square view the dataset's crop is resized to
  input: rgb            # rgb, or rgd (blue replaced by depth)
  copies: 4             # views per training image: the plain one and copies - 1 augmented
  seed: 0
  use_flagged: false    # train on masks the labeller flagged as doubtful
  workers: 2
  augmentation:
    rotate: 180         # degrees, either way
    translate_px: 50
    scale: [1.0, 1.0]
    brightness: 0.2
    contrast: 0.2
    flip: false
