"""Stage mask_label: a mask for every sample of data/raw/<dataset>/, and how good the automatic ones are."""

from __future__ import annotations

import json
from pathlib import Path

from maskgd.data import read_dataset
from maskgd.labeller import LabellerConfig, label_dataset, label_quality, labels_to_json

from common import dataset_params, load_params, write_json


def main() -> None:
    params = load_params()
    name, entry = dataset_params(params)
    stage = dict(params["mask_label"])
    threshold, workers = stage.pop("confidence_threshold"), stage.pop("workers")
    out_dir = Path("data/masks") / name
    labels, skipped = label_dataset(
        read_dataset(Path("data/raw") / name, entry["format"]),
        out_dir,
        policy=entry.get("masks", "auto"),
        config=LabellerConfig(**stage),
        confidence_threshold=threshold,
        workers=workers,
    )
    (out_dir / "labels.json").write_text(json.dumps(labels_to_json(labels, skipped), indent=1) + "\n")
    quality = label_quality(labels, skipped)
    write_json("metrics/mask_label.json", quality)
    print(json.dumps({k: v for k, v in quality.items() if k != "worst"}, indent=2))


if __name__ == "__main__":
    main()
