"""Stage download: data/raw/<dataset>/ and its manifest, from the dataset's configured source."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from maskgd.data.download import DatasetSource, DownloadError, fetch_dataset
from maskgd.data.sample import DatasetError

from common import dataset_params, load_params


def main() -> int:
    params = load_params()
    name, entry = dataset_params(params)
    source = DatasetSource.from_params(entry)
    try:
        manifest = fetch_dataset(
            source,
            out_dir=Path("data/raw") / name,
            downloads_dir=Path("data/downloads"),
            on_corrupt=params["download"]["on_corrupt"],
            workers=params["download"]["workers"],
        )
    except (DownloadError, DatasetError) as error:
        print(f"download: {error}", file=sys.stderr)
        return 1
    print(
        json.dumps(
            {k: v for k, v in manifest.items() if k != "skipped"} | {"skipped": len(manifest["skipped"])}, indent=2
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
