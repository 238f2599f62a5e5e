"""The deployable pipeline on frames it never saw: top-1 accuracy, `Pipeline.predict` latency, and
the latency of one HTTP request to the served `maskgd` model.

    python benchmarks/bench_predict.py                       # a fresh synthetic seed, the project's champion
    python benchmarks/bench_predict.py --model models/ --dataset DIR --format jacquard [--split split.json]
    python benchmarks/bench_predict.py --serve               # also time `mlflow models serve` requests
    python benchmarks/bench_predict.py --root CLONE          # the registry of another checkout

Each frame goes in whole (640x480 here, 1024x1024 for Jacquard), as a camera image would; the target
is the object nearest the view's middle (``central``, as the evaluate stage scores it), and its top-1
grasp is scored against the frame's labels with the project's metric. ``--split`` keeps only the test
images of a split (the ones its models never trained on).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

from maskgd.data import read_dataset
from maskgd.data.synthetic import SyntheticConfig, generate
from maskgd.metrics import rectangle_match
from maskgd.pipeline import load_pipeline
from maskgd.serving import encode_depth, encode_image
from maskgd.tracking import tracking_uri

from common import REPO, context


def frames(args: argparse.Namespace, scratch: Path):
    if args.dataset is None:
        root = scratch / "fresh"
        generate(root, SyntheticConfig(images=args.images, seed=args.seed, workers=2))
        dataset = read_dataset(root, "cornell")
    else:
        dataset = read_dataset(args.dataset, args.format)
    keep = None
    if args.split:
        split = json.loads(Path(args.split).read_text())
        keep = {i for ids in split["test"].values() for i in ids}
    for entry in dataset.entries:
        if keep is None or entry.sample_id in keep:
            yield dataset.load(entry)


def serve_latency(rgb: np.ndarray, depth: np.ndarray | None, requests: int, root: Path) -> float:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = os.environ | {"MLFLOW_TRACKING_URI": tracking_uri(root), "MLFLOW_DISABLE_TELEMETRY": "true"}
    # MLflow starts `uvicorn` by name: the environment's own, where the venv is not activated.
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    server = subprocess.Popen(
        [sys.executable, "-m", "mlflow", "models", "serve", "-m", "models:/maskgd@champion", "--env-manager",
         "local", "--host", "127.0.0.1", "--port", str(port)],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    row = {"image": encode_image(rgb), "target": "central"}
    if depth is not None:
        row["depth"] = encode_depth(depth)
    body = json.dumps({"dataframe_records": [row]}).encode()
    request = urllib.request.Request(
        f"http://127.0.0.1:{port}/invocations", data=body, headers={"Content-Type": "application/json"}
    )
    try:
        for _ in range(240):
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/ping", timeout=2).close()
                break
            except OSError:
                time.sleep(0.5)
        (answer,) = json.loads(urllib.request.urlopen(request, timeout=60).read())["predictions"]  # warm-up
        if "error" in answer:  # an error answers fast: it must not be timed as a prediction
            raise SystemExit(f"the served model answered an error: {answer['error']}")
        start = time.perf_counter()
        for _ in range(requests):
            urllib.request.urlopen(request, timeout=60).read()
        return 1000 * (time.perf_counter() - start) / requests
    finally:
        server.terminate()
        server.wait(timeout=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="models:/maskgd@champion")
    parser.add_argument("--root", type=Path, default=REPO, help="the project whose registry to use")
    parser.add_argument("--dataset", type=Path, help="a dataset folder (default: a fresh synthetic seed)")
    parser.add_argument("--format", default="cornell", choices=("cornell", "jacquard"))
    parser.add_argument("--split", type=Path, help="score only this split's test images")
    parser.add_argument("--images", type=int, default=100, help="fresh synthetic frames")
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--serve", action="store_true", help="also time HTTP requests to the served model")
    args = parser.parse_args()
    pipeline = load_pipeline(args.model, args.root)
    successes, seconds = [], []
    with tempfile.TemporaryDirectory() as scratch:
        for number, sample in enumerate(frames(args, Path(scratch))):
            if number == 0:
                pipeline.predict(sample.rgb, sample.depth)  # warm-up
                first, first_depth = sample.rgb, sample.depth
            start = time.perf_counter()
            best = pipeline.predict(sample.rgb, sample.depth, target="central").best
            seconds.append(time.perf_counter() - start)
            successes.append(best is not None and rectangle_match(best.grasp, sample.grasps))
    results = {
        "frames": len(successes),
        "frame_size": f"{first.shape[1]}x{first.shape[0]}",
        "top1_accuracy": round(float(np.mean(successes)), 4),
        "predict_ms": round(1000 * float(np.mean(seconds)), 1),
        "predict_fps": round(1 / float(np.mean(seconds)), 2),
    }
    if args.serve:
        results["http_request_ms"] = round(serve_latency(first, first_depth, 20, args.root), 1)
    source = str(args.dataset) if args.dataset else f"fresh synthetic seed {args.seed}"
    print(json.dumps({"benchmark": "maskgd predict on unseen frames", **context(), "model": args.model,
                      "data": source, "results": results}, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
