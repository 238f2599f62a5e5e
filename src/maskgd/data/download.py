"""Getting a raw dataset into place: generated, downloaded (with checksums) or from a local path.

Whatever the source, the result is built in a temporary folder beside the output, indexed and
decoded by the dataset's reader, and only then moved into place with its manifest, so a failure
(a checksum mismatch, an unreadable archive, a corrupt image under ``on_corrupt="stop"``) leaves
no partial output behind.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tarfile
import urllib.error
import urllib.request
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from maskgd.data import read_dataset
from maskgd.data.cornell import read_cornell, write_object_ids
from maskgd.data.grouping import group_objects
from maskgd.data.sample import DatasetError, Skipped
from maskgd.data.synthetic import SyntheticConfig, generate

SOURCES = ("synthetic", "url", "path")
_CHUNK = 1 << 20


class DownloadError(RuntimeError):
    """A download or archive that cannot be used; the message names the URL or file."""


@dataclass(frozen=True)
class RemoteFile:
    url: str
    sha256: str
    name: str | None = None

    @property
    def filename(self) -> str:
        return self.name or self.url.rstrip("/").rsplit("/", 1)[-1]


@dataclass
class DatasetSource:
    """One entry of ``params.yaml``'s ``datasets``: where a dataset comes from and its format."""

    source: str
    format: str = "cornell"
    path: str | None = None
    files: list[RemoteFile] = field(default_factory=list)
    synthetic: SyntheticConfig | None = None
    objects: str | None = None  # a grouping file (maskgd.data.grouping) for a Cornell folder without z.txt

    @classmethod
    def from_params(cls, params: dict) -> DatasetSource:
        """From a ``datasets`` entry; keys that other stages read (``masks``, ``depth_range_m``,
        ``crop``) are passed over, unknown ones refused."""
        known = {"source", "format", "path", "files", "synthetic", "objects", "masks", "depth_range_m", "crop"}
        unknown = set(params) - known
        if unknown:
            raise ValueError(f"unknown dataset keys {sorted(unknown)}")
        source = params.get("source")
        if source not in SOURCES:
            raise ValueError(f"dataset source must be one of {SOURCES}, got {source!r}")
        data_format = params.get("format", "cornell")
        if source == "synthetic":
            if data_format != "cornell":
                raise ValueError("the synthetic dataset is written in the cornell format")
            return cls(source, data_format, synthetic=SyntheticConfig(**params.get("synthetic", {})))
        objects = params.get("objects")
        if objects and data_format != "cornell":
            raise ValueError("'objects' (a grouping file written as z.txt) is for the cornell format")
        if source == "path":
            if not params.get("path"):
                raise ValueError("a 'path' source needs 'path': a local folder or archive")
            return cls(source, data_format, path=str(params["path"]), objects=objects)
        files = [RemoteFile(**entry) for entry in params.get("files", [])]
        if not files:
            raise ValueError("a 'url' source needs 'files': a list of {url, sha256}")
        return cls(source, data_format, files=files, objects=objects)


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        while block := handle.read(_CHUNK):
            digest.update(block)
    return digest.hexdigest()


def download(remote: RemoteFile, downloads_dir: Path, timeout: float = 60.0) -> Path:
    """Fetch ``remote`` into ``downloads_dir`` and check its sha256.

    A finished file with the right checksum is reused; an interrupted one (``.part``) resumes with
    an HTTP range request where the server allows it. A wrong checksum deletes the download and
    raises, naming both digests.
    """
    downloads_dir.mkdir(parents=True, exist_ok=True)
    target = downloads_dir / remote.filename
    if target.exists() and sha256_of(target) == remote.sha256.lower():
        return target
    partial = target.with_name(target.name + ".part")
    offset = partial.stat().st_size if partial.exists() else 0
    request = urllib.request.Request(remote.url, headers={"Range": f"bytes={offset}-"} if offset else {})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            resumed = offset > 0 and getattr(response, "status", 200) == 206
            with partial.open("ab" if resumed else "wb") as handle:
                shutil.copyfileobj(response, handle, _CHUNK)
    except urllib.error.HTTPError as error:
        if error.code == 416 and offset:  # the part file is already complete
            pass
        else:
            raise DownloadError(f"{remote.url}: HTTP {error.code} {error.reason}") from error
    except (urllib.error.URLError, OSError) as error:
        raise DownloadError(f"{remote.url}: download failed ({error}); run again to resume") from error
    actual = sha256_of(partial)
    if actual != remote.sha256.lower():
        partial.unlink()
        raise DownloadError(
            f"{remote.url}: sha256 mismatch: expected {remote.sha256.lower()}, got {actual}; the download was deleted"
        )
    partial.replace(target)
    return target


def is_archive(path: Path) -> bool:
    return zipfile.is_zipfile(path) or (path.is_file() and tarfile.is_tarfile(path))


def extract(archive: Path, destination: Path) -> None:
    """Unpack a zip or tar archive (any compression) into ``destination``, refusing members that
    would land outside it."""
    destination.mkdir(parents=True, exist_ok=True)
    try:
        if zipfile.is_zipfile(archive):
            with zipfile.ZipFile(archive) as bundle:
                root = destination.resolve()
                for member in bundle.namelist():
                    if not (destination / member).resolve().is_relative_to(root):
                        raise DownloadError(f"{archive}: member {member!r} would extract outside the dataset folder")
                bundle.extractall(destination)
        else:
            with tarfile.open(archive) as bundle:
                bundle.extractall(destination, filter="data")
    except (zipfile.BadZipFile, tarfile.TarError, EOFError, OSError) as error:
        raise DownloadError(f"{archive}: unreadable archive ({error})") from error


def _materialise(source: DatasetSource, work: Path, downloads_dir: Path, out_dir: Path) -> str:
    """Put the raw files of ``source`` under ``work``; return where they came from, to name files
    in messages (the work folder itself is gone by the time anyone reads them)."""
    if source.source == "synthetic":
        generate(work, source.synthetic)
        return str(out_dir)
    if source.source == "path":
        path = Path(source.path).expanduser()
        if path.is_dir():
            shutil.copytree(path, work, dirs_exist_ok=True)
        elif path.is_file():
            if not is_archive(path):
                raise DownloadError(f"{path}: neither a folder nor a zip or tar archive")
            extract(path, work)
        else:
            raise DownloadError(f"{path}: no such folder or archive")
        return str(path)
    origins = []
    for remote in source.files:
        fetched = download(remote, downloads_dir)
        if is_archive(fetched):
            extract(fetched, work)
        else:
            shutil.copy2(fetched, work / fetched.name)
        origins.append(str(fetched))
    return origins[0] if len(origins) == 1 else str(downloads_dir)


def _write_grouping(work: Path, grouping_path: Path, origin: str) -> None:
    """Give a Cornell folder that lacks ``z.txt`` its object ids from a grouping file, as ``z.txt``, so
    every later reader (and the object-wise split) sees them."""
    if any(work.rglob("z.txt")):
        raise DownloadError(f"{origin}: has its own z.txt; drop 'objects: {grouping_path}' from the dataset entry")
    frames = group_objects(read_cornell(work), grouping_path)
    write_object_ids(work / "z.txt", {entry.sample_id: entry.object_id for entry in frames.entries})


def fetch_dataset(
    source: DatasetSource, out_dir: Path, downloads_dir: Path, on_corrupt: str = "stop", workers: int = 1
) -> dict:
    """Build ``out_dir`` from ``source``, validate it with the reader and write
    ``<out_dir>.manifest.json``; returns the manifest.

    ``on_corrupt``: ``"stop"`` raises if any sample fails to decode (listing every bad file);
    ``"skip"`` keeps the files but records each bad sample, with the reason, in the manifest.
    ``workers``: processes that decode the samples.
    """
    if on_corrupt not in ("stop", "skip"):
        raise ValueError(f"on_corrupt must be 'stop' or 'skip', got {on_corrupt!r}")
    out_dir = Path(out_dir)
    work = out_dir.with_name(f".{out_dir.name}.partial")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    try:
        origin = _materialise(source, work, downloads_dir, out_dir)
        if source.objects:
            _write_grouping(work, Path(source.objects), origin)
        dataset = read_dataset(work, source.format)
        rejected = dataset.verify(workers)
        dataset.skipped = [Skipped(s.path, s.reason.replace(str(work), origin)) for s in dataset.skipped]
        if rejected and on_corrupt == "stop":
            listing = "\n".join(f"  {s.reason}" for s in dataset.skipped[-len(rejected) :])
            raise DatasetError(f"{len(rejected)} corrupt sample(s); fix them or set on_corrupt: skip\n{listing}")
        files = [p for p in work.rglob("*") if p.is_file()]
        manifest = (
            {"dataset": out_dir.name, "source": source.source, "origin": origin}
            | dataset.summary()
            | {
                "files": len(files),
                "bytes": sum(p.stat().st_size for p in files),
            }
        )
        manifest["skipped"] = [
            {"path": str(Path(item["path"]).relative_to(work)), "reason": item["reason"]}
            for item in manifest["skipped"]
        ]
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    shutil.rmtree(out_dir, ignore_errors=True)
    work.replace(out_dir)
    manifest_path = out_dir.with_name(f"{out_dir.name}.manifest.json")
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest
