# Parameters of every stage, one section per stage (dvc.yaml lists the keys each stage reads).

# The dataset the pipeline runs on: a key of `datasets`.
dataset: synthetic

# Where each dataset comes from. `format` names its reader (cornell or jacquard); `source` is
#   synthetic: generated here, in the Cornell layout (keys: maskgd.data.synthetic.SyntheticConfig);
#   path:      a local folder or a zip/tar archive you already have;
#   url:       files to download, each {url, sha256}; archives are extracted.
datasets:
  synthetic:
    format: cornell
    source: synthetic
    images: 500
    images_per_object: 5
    seed: 0
    background: plain
    workers: 2
  jacquard_samples:
    format: jacquard
    source: path
    path: ../shared/realdata/jacquard_samples_SteveHao74_ggcnn_shahao/Jacquard_Samples
  cornell:
    format: cornell
    source: path
    path: ~/datasets/cornell  # the Cornell archive's folder (01..10) or the archive itself

download:
  on_corrupt: stop  # stop: any undecodable sample stops the stage; skip: list it in the manifest
