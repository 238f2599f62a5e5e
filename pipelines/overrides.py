"""Print a profile's overrides as `dvc exp run` arguments: `dvc exp run $(python pipelines/overrides.py FILE)`.

A profile (profiles/*.yaml) maps dotted params.yaml keys to values, so one code path serves every
configuration and `dvc exp show` compares them.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml


def main() -> None:
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    overrides = yaml.safe_load(Path(sys.argv[1]).read_text())
    arguments = []
    for key, value in overrides.items():
        # `$(...)` splits on spaces and keeps quotes, so values are written without either: compact
        # JSON for numbers, lists and null (DVC reads -S values as YAML), strings as they are.
        text = value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))
        if any(c.isspace() or c in "'\"" for c in text):
            raise SystemExit(f"{sys.argv[1]}: {key}: values must not contain spaces or quotes")
        arguments.append(f"-S {key}={text}")
    print(" ".join(arguments))


if __name__ == "__main__":
    main()
