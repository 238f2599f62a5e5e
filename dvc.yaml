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
