"""The ``maskgd`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from maskgd.data import READERS, DatasetError, read_dataset
from maskgd.data.synthetic import BACKGROUND_FAMILIES, SyntheticConfig, generate


def _synthesize(args: argparse.Namespace) -> int:
    config = SyntheticConfig(
        images=args.images,
        seed=args.seed,
        backgrounds=tuple(args.backgrounds),
        images_per_object=args.images_per_object,
        depth_format=args.depth_format,
        workers=args.workers,
    )
    summary = generate(args.out_dir, config)
    print(
        f"{summary['images']} images of {summary['objects']} objects, "
        f"{summary['positive_rectangles']} positive and {summary['negative_rectangles']} negative rectangles "
        f"in {args.out_dir}"
    )
    return 0


def _inspect(args: argparse.Namespace) -> int:
    dataset = read_dataset(args.root, args.format)
    if args.verify:
        dataset.verify()
    print(json.dumps(dataset.summary(), indent=2))
    return 0


def _models(args: argparse.Namespace) -> int:
    # MLflow (seconds to import) only for the commands that use it, not for synthesize or inspect.
    from maskgd.registry import describe
    from maskgd.tracking import use_store

    rows = describe(use_store(args.root))
    if not rows:
        print(f"no registered models in {args.root / 'mlruns'}")
        return 0
    print(f"{'model':<26} {'version':>7}  {'aliases':<22} {'score':>8}  {'parent':<30}  split")
    for row in rows:
        score = f"{float(row['score']):.4f}" if row["score"] else "-"
        aliases = ",".join(row["aliases"]) or "-"
        parent = (row["parent"] or "-").removeprefix("models:/")
        print(f"{row['name']:<26} {row['version']:>7}  {aliases:<22} {score:>8}  {parent:<30}  {row['split'] or '-'}")
        # A champion scored again where a fine-tuning was evaluated: its score beside the newer version's.
        for split, elsewhere in row["scores_elsewhere"].items():
            print(f"{'':<26} {'':>7}  {'scored on':<22} {float(elsewhere):>8.4f}  {'':<30}  {split}")
    return 0


def _promote(args: argparse.Namespace) -> int:
    # MLflow (seconds to import) only for the commands that use it, not for synthesize or inspect.
    from maskgd.registry import RegistryError, promote
    from maskgd.tracking import use_store

    try:
        promote(use_store(args.root), args.name, args.version)
    except RegistryError as error:
        print(f"maskgd promote: {error}", file=sys.stderr)
        return 1
    print(f"{args.name} version {args.version} is now champion")
    return 0


def _predict(args: argparse.Namespace) -> int:
    # torch, Lightning and MLflow (seconds to import) only for the command that runs the models.
    from maskgd.data.images import read_depth, read_rgb, write_rgb
    from maskgd.overlays import draw_prediction
    from maskgd.pipeline import PipelineError, crop_for_scale, load_pipeline, parse_crop, parse_target

    if args.depth and len(args.depth) != len(args.images):
        print(f"maskgd predict: {len(args.images)} images but {len(args.depth)} depth maps", file=sys.stderr)
        return 2
    target = parse_target(args.target)
    try:
        pipeline = load_pipeline(args.model, args.root)
        pipeline = pipeline.with_turns(args.turns) if args.turns else pipeline
        crop = crop_for_scale(pipeline.view, args.scale) if args.scale else parse_crop(args.crop)
    except (PipelineError, ValueError) as error:
        print(f"maskgd predict: {error}", file=sys.stderr)
        return 1
    results, failed = [], 0
    for number, image_path in enumerate(args.images):
        # One bad image is reported in its own entry; the others still get their grasps.
        try:
            rgb = read_rgb(image_path)
            depth = read_depth(args.depth[number], args.depth_scale) if args.depth else None
            prediction = pipeline.predict(rgb, depth, target, args.top_k, crop, args.colour_only)
        except (DatasetError, PipelineError) as error:
            message = str(error) if str(image_path) in str(error) else f"{image_path}: {error}"
            print(f"maskgd predict: {message}", file=sys.stderr)
            results.append({"image": str(image_path), "error": message})
            failed += 1
            continue
        results.append({"image": str(image_path)} | prediction.to_dict())
        if args.overlay:
            write_rgb(args.overlay / f"{image_path.stem}_grasps.png", draw_prediction(rgb, prediction))
    report = json.dumps({"model": str(args.model), "target": args.target, "images": results}, indent=2)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(report + "\n")
    else:
        print(report)
    return 1 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="maskgd", description="Mask-GD: segmentation-based robotic grasp detection")
    commands = parser.add_subparsers(dest="command", required=True)

    synthesize = commands.add_parser("synthesize", help="write a synthetic dataset in the Cornell layout")
    synthesize.add_argument("out_dir", type=Path)
    synthesize.add_argument("--images", type=int, default=500)
    synthesize.add_argument("--seed", type=int, default=0)
    synthesize.add_argument(
        "--backgrounds", nargs="+", choices=BACKGROUND_FAMILIES, default=["plain"], help="table families to draw from"
    )
    synthesize.add_argument("--images-per-object", type=int, default=5)
    synthesize.add_argument(
        "--depth-format",
        choices=("tiff", "pcd"),
        default="tiff",
        help="depth as pcdXXXXd.tiff images or as Cornell point clouds pcdXXXX.txt",
    )
    synthesize.add_argument("--workers", type=int, default=1, help="processes; the output is the same for any number")
    synthesize.set_defaults(run=_synthesize)

    inspect = commands.add_parser("inspect", help="index a dataset folder and print what the reader found")
    inspect.add_argument("root", type=Path)
    inspect.add_argument("--format", choices=sorted(READERS), default="cornell")
    inspect.add_argument("--verify", action="store_true", help="also decode every image")
    inspect.set_defaults(run=_inspect)

    models = commands.add_parser("models", help="registered models, versions, aliases and test scores")
    models.add_argument("--root", type=Path, default=Path.cwd(), help="the project (holding mlruns/)")
    models.set_defaults(run=_models)

    promote = commands.add_parser("promote", help="make a registered version the champion")
    promote.add_argument("name")
    promote.add_argument("version")
    promote.add_argument("--root", type=Path, default=Path.cwd(), help="the project (holding mlruns/)")
    promote.set_defaults(run=_promote)

    predict = commands.add_parser("predict", help="objects and grasps in your own images (JSON, and overlay pictures)")
    predict.add_argument("images", nargs="+", type=Path, metavar="IMAGE")
    predict.add_argument(
        "--depth", nargs="+", type=Path, metavar="D", help="depth maps in metres (TIFF), one per image"
    )
    predict.add_argument(
        "--depth-scale",
        type=float,
        metavar="M",
        help="metres per unit of integer depth images (a camera's 16-bit PNG: 0.001 for millimetres)",
    )
    predict.add_argument(
        "--colour-only",
        action="store_true",
        help="a colour camera (no --depth): find the objects by colour in the view's middle (weaker than with depth)",
    )
    predict.add_argument(
        "--model",
        default="models:/maskgd@champion",
        help="a registry URI, a saved pipeline folder, or a folder with segmenter/ and grasp/ checkpoints",
    )
    predict.add_argument("--root", type=Path, default=Path.cwd(), help="the project (holding mlruns/)")
    predict.add_argument(
        "--target",
        default="all",
        help="all, central (the object nearest the view's middle), largest, an object's index (largest first), "
        "or a pixel x,y on it",
    )
    predict.add_argument("--top-k", type=int, default=5, help="grasps per object")
    predict.add_argument(
        "--turns",
        type=int,
        choices=range(1, 5),
        help="quarter turns the detector looks at each object in (default: the model's, as it was evaluated)",
    )
    framing = predict.add_mutually_exclusive_group()
    framing.add_argument(
        "--crop",
        metavar="SIDE|LEFT,TOP,SIDE",
        help="the square of your frame that shows what the training crop showed (default: the training crop)",
    )
    framing.add_argument(
        "--scale", type=float, help="your camera's pixels per training-camera pixel: a centred crop that size"
    )
    predict.add_argument("--out", type=Path, help="write the JSON here (default: standard output)")
    predict.add_argument("--overlay", type=Path, metavar="DIR", help="write <image>_grasps.png pictures here")
    predict.set_defaults(run=_predict)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (DatasetError, FileExistsError, ValueError) as error:
        print(f"maskgd {args.command}: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
