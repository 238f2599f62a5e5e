"""Stage augment: training-ready parts under data/prepared/<dataset>/, augmented copies for training only."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

from maskgd.augment import AugmentConfig, ViewConfig
from maskgd.data import read_dataset
from maskgd.data.prepared import MaskChoice, object_size_quantile, prepare_part, write_view_config
from maskgd.splits import Split

from common import dataset_params, load_params, write_json


def main() -> None:
    params = load_params()
    name, entry = dataset_params(params)
    stage = params["augment"]
    dataset = read_dataset(Path("data/raw") / name, entry["format"])
    split = Split.read(Path("data/splits") / name / "split.json")
    labels = json.loads((Path("data/masks") / name / "labels.json").read_text())["labels"]
    sources = {label["sample_id"]: label["source"] for label in labels}
    flagged = sorted(label["sample_id"] for label in labels if label["flagged"])
    view = ViewConfig(
        crop=entry["crop"], size=stage["size"], input=stage["input"], depth_range_m=tuple(entry["depth_range_m"])
    )
    augmentation = AugmentConfig(**stage["augmentation"])
    labelled = MaskChoice(Path("data/masks") / name, sources)
    truthful = MaskChoice(Path("data/masks") / name, sources, prefer_shipped=True)

    out_dir = Path("data/prepared") / name
    shutil.rmtree(out_dir, ignore_errors=True)
    report = {"flagged_masks_left_out_of_training": flagged if not stage["use_flagged"] else []}
    for part, ids in split.parts.items():
        training = part in ("train", "val")
        if training and not stage["use_flagged"]:
            ids = [i for i in ids if i not in flagged]  # a doubtful mask must not teach the segmenter
        report[part] = prepare_part(
            dataset,
            ids,
            out_dir / part,
            view,
            labelled if training else truthful,
            copies=stage["copies"] if part == "train" else 1,
            augment_config=augmentation,
            seed=stage["seed"],
            workers=stage["workers"],
        )
    # The detector has seen few objects larger than this: the deployed pipeline frames those wider.
    quantile = stage["largest_object_quantile"]
    largest = None if quantile is None else object_size_quantile(out_dir / "train", quantile)
    write_view_config(out_dir, replace(view, largest_object=largest))
    shift_dir = Path("data/splits") / name / "background_shift"
    if shift_dir.exists():
        shifted = read_dataset(shift_dir, entry["format"])
        report["background_shift"] = prepare_part(
            shifted,
            shifted.sample_ids,
            out_dir / "background_shift",
            view,
            MaskChoice(None, {}),
            workers=stage["workers"],
        )
    write_json(out_dir / "report.json", report)
    print(
        json.dumps(
            {
                part: {k: v for k, v in r.items() if k != "skipped"} | {"skipped": len(r["skipped"])}
                for part, r in report.items()
                if isinstance(r, dict)
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
