"""Stage split: seeded train / val / test lists; for synthetic data also the background-shift test set
(the test scenes on a held-out table family) and multi-object scenes of the test objects (frames for
the whole pipeline, target by target)."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

from maskgd.data import read_dataset
from maskgd.data.synthetic import BACKGROUND_FAMILIES, SyntheticConfig, generate, generate_multi_object
from maskgd.splits import make_split

from common import dataset_params, load_params


def main() -> None:
    params = load_params()
    name, entry = dataset_params(params)
    stage = params["split"]
    dataset = read_dataset(Path("data/raw") / name, entry["format"])
    labelled = json.loads((Path("data/masks") / name / "labels.json").read_text())
    usable = {label["sample_id"] for label in labelled["labels"]}  # the labelling stage skips corrupt samples
    entries = [e for e in dataset.entries if e.sample_id in usable]
    split = make_split(
        [e.sample_id for e in entries],
        [e.object_id for e in entries],
        protocol=stage["protocol"],
        folds=stage["folds"],
        fold=stage["fold"],
        val_fraction=stage["val_fraction"],
        seed=stage["seed"],
    )
    out_dir = Path("data/splits") / name
    shutil.rmtree(out_dir, ignore_errors=True)
    out_dir.mkdir(parents=True)
    (out_dir / "split.json").write_text(split.to_json())
    counts = {part: len(ids) for part, ids in split.parts.items()}

    if stage["background_shift"] and entry["source"] == "synthetic":
        # The same test scenes (objects, poses, grasps, light) on tables of a family no view trained on.
        config = SyntheticConfig(**entry["synthetic"])
        family = stage["background_shift"]
        if family in config.backgrounds:
            raise SystemExit(
                f"split.background_shift: {family!r} is one of the training families {list(config.backgrounds)}; "
                f"hold out another of {BACKGROUND_FAMILIES}"
            )
        test_ids = sorted({i for ids in split.test.values() for i in ids})
        shifted = replace(config, backgrounds=(family,))
        generate(out_dir / "background_shift", shifted, indices=[int(i) - config.first_image_id for i in test_ids])
        counts["background_shift"] = {"family": family, "images": len(test_ids)}
    if stage["multi_object_scenes"] and entry["source"] == "synthetic":
        config = SyntheticConfig(**entry["synthetic"])
        test_ids = {i for ids in split.test.values() for i in ids}
        test_objects = sorted({int(e.object_id) for e in entries if e.sample_id in test_ids})
        multi = replace(config, first_image_id=config.first_image_id + config.images)
        if len(test_objects) >= 2:  # 2-5 objects a scene, as many as there are test objects
            counts["multi_object"] = generate_multi_object(
                out_dir / "multi_object",
                multi,
                stage["multi_object_scenes"],
                test_objects,
                (2, min(5, len(test_objects))),
            )
    print(json.dumps({"protocol": split.protocol, "seed": split.seed} | counts, indent=2))


if __name__ == "__main__":
    main()
