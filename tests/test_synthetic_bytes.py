"""The data stages write the same bytes whichever vector instructions the CPU offers (issue 29).

numpy, OpenCV and OpenBLAS each pick a code path for the CPU they find; a float32 sine, blur or colour
conversion rounds differently on a wider path, and a stored pixel moves. These tests run the synthetic
world (every table family, the held-out family, multi-object scenes), the automatic labeller and the
augment stage's views once as this CPU runs them and once with every library held to its SSE paths
(the switches each library reads at start-up), and compare every file written. On an AVX-512 CPU that
compares its AVX-512 paths with SSE, on an AVX2 CPU its AVX2 paths; docs/benchmarks.md says on which
CPUs it has passed."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

# What each library reads at import: numpy's dispatch groups above its x86-64-v2 baseline, OpenCV's
# dispatched extensions (its AVX-512 groups by their own names: disabling AVX2 leaves them on),
# OpenBLAS's kernel set (Nehalem: SSE only). A name the CPU lacks only draws a warning.
NARROW = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
    "OPENCV_CPU_DISABLE": "AVX512-SKX,AVX512-CLX,AVX_VNNI,FP16,AVX2,FMA3,AVX,POPCNT,SSSE3",
    "OPENBLAS_CORETYPE": "Nehalem",
}

# Renders, labels and augments into the folder it is given and prints every file's digest.
STAGES = textwrap.dedent(
    """
    import hashlib, json, sys
    from dataclasses import replace
    from pathlib import Path

    from maskgd.augment import AugmentConfig, ViewConfig
    from maskgd.data import read_cornell
    from maskgd.data.prepared import MaskChoice, prepare_part
    from maskgd.data.synthetic import BACKGROUND_FAMILIES, SyntheticConfig, generate, generate_multi_object, make_table
    from maskgd.labeller import LabellerConfig, label_dataset

    def main():
        out = Path(sys.argv[1])
        families = tuple(f for f in BACKGROUND_FAMILIES if f != "stone")
        config = SyntheticConfig(images=12, images_per_object=2, seed=5, tables_per_family=1, backgrounds=families)
        generate(out / "raw", config)
        generate(out / "stone", replace(config, backgrounds=("stone",)), indices=[0, 3, 7])
        generate_multi_object(out / "multi", replace(config, first_image_id=200), 2, list(range(6)), (2, 4))
        dataset = read_cornell(out / "raw")
        label_dataset(dataset, out / "masks", policy="auto", config=LabellerConfig())
        view = ViewConfig(crop=320, size=96, input="rgb", depth_range_m=(0.4, 1.2))
        prepare_part(dataset, dataset.sample_ids[:4], out / "views", view, MaskChoice(None, {}), copies=3,
                     augment_config=AugmentConfig(rotate=180, translate_px=40, brightness=0.2, contrast=0.2))
        files = sorted(p for p in out.rglob("*") if p.is_file())
        digests = {str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}
        # Every table of the default world (seed 0, 8 a family): a rounding flip shows on some only.
        for family in BACKGROUND_FAMILIES:
            for table in range(8):
                image = make_table(SyntheticConfig(), family, table)[0]
                digests[f"tables/{family}{table}"] = hashlib.sha256(image.tobytes()).hexdigest()
        print(json.dumps(digests))

    if __name__ == "__main__":
        main()
    """
)


def written(tmp_path, name, narrow):
    env = {key: value for key, value in os.environ.items() if key not in NARROW} | (NARROW if narrow else {})
    script = tmp_path / "stages.py"
    script.write_text(STAGES)
    result = subprocess.run(
        [sys.executable, str(script), str(tmp_path / name)], env=env, capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.splitlines()[-1])


@pytest.mark.slow  # 23-29 s: two worlds written in subprocesses, one with every library held to SSE
def test_the_data_stages_write_the_same_bytes_on_narrower_vector_paths(tmp_path):
    """Fails where a CPU-dependent float32 path is left in: planted by hand, OpenCV's uint8 HSV
    conversion in the ``photo`` tables (as before issue 29) made ``tables/photo2`` differ, and float32
    pixel coordinates (numpy's vector sines) ``tables/fabric5``."""
    wide, narrow = written(tmp_path, "wide", narrow=False), written(tmp_path, "narrow", narrow=True)
    assert wide.keys() == narrow.keys()
    kinds = {path.rsplit(".", 1)[-1] for path in wide}
    assert {"png", "tiff", "txt", "json"} <= kinds  # frames, depth, grasps, labels: each kind compared
    assert len(wide) > 60
    assert [path for path in wide if wide[path] != narrow[path]] == []
