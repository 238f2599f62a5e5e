"""Stage resolve_parents: fix what each training stage's ``init_from`` names right now.

An alias (``models:/maskgd-segmenter@champion``) can move while params.yaml stays the same, so this
stage runs on every ``dvc repro`` (it takes seconds) and writes each training stage's parent to
``models/parents/<stage>.json``, which that stage depends on: the training re-runs when its parent
changed (an alias moved, a checkpoint was rewritten) and only then.
"""

from __future__ import annotations

from maskgd.lineage import names_parent, resolve_parent

from common import PARENTS, ROOT, load_params, write_json


def init_from_per_stage(params: dict) -> dict[str, str]:
    grasp = params["train_grasp"]["init_from"]
    return {
        "segmenter": params["train_segmenter"]["init_from"],
        "grasp": grasp["maskgd"],
        "grasp_whole_image": grasp["whole_image"],
    }


def main() -> None:
    wanted = init_from_per_stage(load_params())
    client = None
    if any(names_parent(spec) for spec in wanted.values()):
        from maskgd.tracking import use_store  # MLflow: only when the registry is asked (seconds to import)

        client = use_store(ROOT)
    for stage, init_from in wanted.items():
        parent = resolve_parent(init_from, client)
        write_json(PARENTS / f"{stage}.json", {"init_from": init_from, "parent": parent and parent.to_dict()})
        print(f"{stage}: {parent.uri if parent else 'from scratch'}")


if __name__ == "__main__":
    main()
