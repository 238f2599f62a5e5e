stages:
  download:
    cmd: python pipelines/download.py
    deps:
      - pipelines/download.py
      - pipelines/common.py
      - src/maskgd/data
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
      - src/maskgd/masks.py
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
      - src/maskgd/augment.py
      - src/maskgd/data/prepared.py
      - data/raw/${dataset}
      - data/masks/${dataset}
      - data/splits/${dataset}
    params:
      - datasets.${dataset}.depth_range_m
      - datasets.${dataset}.crop
      - augment
    outs:
      - data/prepared/${dataset}
