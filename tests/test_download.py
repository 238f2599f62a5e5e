import http.server
import json
import shutil
import tarfile
import threading
import zipfile
from pathlib import Path

import pytest

from maskgd.data import DatasetError, read_cornell
from maskgd.data.download import DatasetSource, DownloadError, RemoteFile, download, fetch_dataset, sha256_of

from conftest import SMALL_SYNTHETIC


class RangeHandler(http.server.SimpleHTTPRequestHandler):
    """Serves a folder on loopback and honours 'Range: bytes=N-' like a real file server."""

    ranges: list[str] = []

    def log_message(self, *args):
        pass

    def do_GET(self):
        path = Path(self.translate_path(self.path))
        if not path.is_file():
            self.send_error(404)
            return
        data = path.read_bytes()
        wanted = self.headers.get("Range")
        RangeHandler.ranges.append(wanted)
        start = int(wanted.split("=")[1].rstrip("-")) if wanted else 0
        self.send_response(206 if wanted else 200)
        self.send_header("Content-Length", str(len(data) - start))
        self.end_headers()
        self.wfile.write(data[start:])


@pytest.fixture
def server(tmp_path):
    served = tmp_path / "served"
    served.mkdir()
    handler = lambda *args, **kwargs: RangeHandler(*args, directory=str(served), **kwargs)  # noqa: E731
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    RangeHandler.ranges = []
    yield served, f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()


@pytest.fixture
def archive(synthetic_root, tmp_path) -> Path:
    path = tmp_path / "cornell.zip"
    with zipfile.ZipFile(path, "w") as bundle:
        for file in synthetic_root.rglob("*"):
            bundle.write(file, Path("cornell") / file.relative_to(synthetic_root))
    return path


def test_synthetic_source_writes_dataset_and_manifest(tmp_path):
    params = {
        "source": "synthetic",
        "format": "cornell",
        "synthetic": {"images": 4, "images_per_object": 2, "seed": 1, "tables_per_family": 1},
    }
    manifest = fetch_dataset(DatasetSource.from_params(params), tmp_path / "raw" / "synthetic", tmp_path / "dl")
    assert (tmp_path / "raw" / "synthetic" / "01" / "pcd0103r.png").exists()
    on_disk = json.loads((tmp_path / "raw" / "synthetic.manifest.json").read_text())
    assert on_disk == manifest
    assert manifest["dataset"] == "synthetic" and manifest["samples"] == 4 and manifest["objects"] == 2
    assert manifest["skipped"] == [] and manifest["files"] > 4 * 5


@pytest.mark.parametrize("kind", ["folder", "zip", "tar.gz"])
def test_path_source_takes_folders_and_archives(kind, synthetic_root, archive, tmp_path):
    if kind == "folder":
        path = synthetic_root
    elif kind == "zip":
        path = archive
    else:
        path = tmp_path / "cornell.tar.gz"
        with tarfile.open(path, "w:gz") as bundle:
            bundle.add(synthetic_root, arcname="cornell")
    source = DatasetSource.from_params({"source": "path", "format": "cornell", "path": str(path)})
    manifest = fetch_dataset(source, tmp_path / "raw" / "cornell", tmp_path / "dl")
    assert manifest["samples"] == SMALL_SYNTHETIC.images


def test_url_source_checks_sha256_and_resumes(server, archive, tmp_path):
    served, base = server
    shutil.copy2(archive, served / "cornell.zip")
    digest = sha256_of(archive)
    downloads = tmp_path / "dl"
    downloads.mkdir()
    # An interrupted earlier download: the first half is already here.
    half = archive.read_bytes()[: archive.stat().st_size // 2]
    (downloads / "cornell.zip.part").write_bytes(half)
    source = DatasetSource.from_params({"source": "url", "files": [{"url": f"{base}/cornell.zip", "sha256": digest}]})
    manifest = fetch_dataset(source, tmp_path / "raw" / "cornell", downloads)
    assert manifest["samples"] == SMALL_SYNTHETIC.images
    assert RangeHandler.ranges == [f"bytes={len(half)}-"]
    assert sha256_of(downloads / "cornell.zip") == digest and not (downloads / "cornell.zip.part").exists()
    # A finished download with the right checksum is not fetched again.
    download(RemoteFile(f"{base}/cornell.zip", digest), downloads)
    assert len(RangeHandler.ranges) == 1


def test_wrong_checksum_stops_without_partial_output(server, archive, tmp_path):
    served, base = server
    shutil.copy2(archive, served / "cornell.zip")
    source = DatasetSource.from_params({"source": "url", "files": [{"url": f"{base}/cornell.zip", "sha256": "0" * 64}]})
    out = tmp_path / "raw" / "cornell"
    with pytest.raises(DownloadError, match=r"cornell.zip: sha256 mismatch: expected 0{64}, got [0-9a-f]{64}"):
        fetch_dataset(source, out, tmp_path / "dl")
    assert not out.exists() and list((tmp_path / "raw").iterdir()) == []
    assert list((tmp_path / "dl").iterdir()) == []


def test_missing_url_and_unreadable_archive(server, tmp_path):
    served, base = server
    with pytest.raises(DownloadError, match="HTTP 404"):
        download(RemoteFile(f"{base}/nothing.zip", "0" * 64), tmp_path / "dl")
    broken = tmp_path / "broken.tar.gz"
    broken.write_bytes(b"\x1f\x8b\x08\x00" + b"not really gzip" * 50)
    source = DatasetSource.from_params({"source": "path", "path": str(broken)})
    with pytest.raises(DownloadError, match="broken.tar.gz"):
        fetch_dataset(source, tmp_path / "raw" / "cornell", tmp_path / "dl")
    assert list((tmp_path / "raw").iterdir()) == []


def test_corrupt_sample_stops_or_is_skipped_and_listed(synthetic_root, tmp_path):
    source_dir = tmp_path / "source"
    shutil.copytree(synthetic_root, source_dir)
    image = source_dir / "01" / "pcd0102r.png"
    image.write_bytes(image.read_bytes()[:3000])
    source = DatasetSource.from_params({"source": "path", "path": str(source_dir)})
    out = tmp_path / "raw" / "cornell"
    with pytest.raises(DatasetError, match=f"(?s)1 corrupt sample.*{source_dir}/01/pcd0102r.png: not a readable"):
        fetch_dataset(source, out, tmp_path / "dl")
    assert not out.exists()
    manifest = fetch_dataset(source, out, tmp_path / "dl", on_corrupt="skip")
    assert manifest["samples"] == SMALL_SYNTHETIC.images - 1
    assert manifest["skipped"][0]["path"] == "01/pcd0102r.png"
    assert manifest["skipped"][0]["reason"].startswith(f"{source_dir}/01/pcd0102r.png: not a readable image")
    assert image.read_bytes() == (out / "01" / "pcd0102r.png").read_bytes()  # nothing deleted


@pytest.mark.parametrize(
    "params, message",
    [
        ({"source": "ftp"}, "source must be one of"),
        ({"source": "path"}, "needs 'path'"),
        ({"source": "url", "files": []}, "needs 'files'"),
        ({"source": "synthetic", "format": "jacquard"}, "cornell format"),
        ({"source": "path", "path": "x", "imgaes": 3}, "unknown dataset keys"),
    ],
)
def test_bad_source_params(params, message):
    with pytest.raises(ValueError, match=message):
        DatasetSource.from_params(params)


def official_frames(cornell_official: Path, folder: Path, ids: list[str]) -> Path:
    """Links to a few of the official Cornell frames, in the archive's layout."""
    (folder / "01").mkdir(parents=True)
    for image_id in ids:
        for suffix in ("r.png", "d.tiff", "cpos.txt", "cneg.txt"):
            (folder / "01" / f"pcd{image_id}{suffix}").symlink_to(cornell_official / "01" / f"pcd{image_id}{suffix}")
    return folder


def test_a_grouping_file_gives_a_cornell_folder_its_object_ids(cornell_official, tmp_path):
    """The official frames come without z.txt: the download writes one from the grouping, so the split
    can hold out whole objects; a frame the grouping misses, or a folder with its own z.txt, stops it."""
    folder = official_frames(cornell_official, tmp_path / "frames", ["0100", "0101", "0104", "0105", "0106"])
    grouping = tmp_path / "objects.csv"
    grouping.write_text(
        "image_id,object,role\n0100,remote,test\n0101,remote,test\n0104,stapler,test\n0105,stapler,test\n"
    )
    params = {"source": "path", "format": "cornell", "path": str(folder), "objects": str(grouping)}
    with pytest.raises(DatasetError, match="does not list frame 0106"):
        fetch_dataset(DatasetSource.from_params(params), tmp_path / "raw" / "frames", tmp_path / "dl")
    assert not (tmp_path / "raw" / "frames").exists()

    grouping.write_text(grouping.read_text() + "0106,glasses,validation\n")
    manifest = fetch_dataset(DatasetSource.from_params(params), tmp_path / "raw" / "frames", tmp_path / "dl")
    assert manifest["samples"] == 5 and manifest["objects"] == 3
    objects = {e.sample_id: e.object_id for e in read_cornell(tmp_path / "raw" / "frames").entries}
    assert objects == {"0100": "0", "0101": "0", "0104": "1", "0105": "1", "0106": "2"}

    (folder / "z.txt").write_text("100 7 remote\n")
    with pytest.raises(DownloadError, match="has its own z.txt"):
        fetch_dataset(DatasetSource.from_params(params), tmp_path / "raw" / "again", tmp_path / "dl")
