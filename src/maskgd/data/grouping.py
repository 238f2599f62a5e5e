"""Object grouping files: which object each frame of a real set shows, and the role its object plays,
for a folder that does not say (Cornell's official frames in shared/realdata come without ``z.txt``).

A CSV with the header ``image_id,object,role``; lines that start with ``#`` are comments (how the
file was made, the rule that gave the roles). ``image_id`` is the frame's id as its reader gives it
(Cornell's ``0100``); ``role`` is the object's: ``validation`` (kept apart for choices) or ``test``
(the frames a set reports), the same on every frame of one object.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, replace
from pathlib import Path

from maskgd.data.sample import DatasetError, GraspDataset

COLUMNS = ("image_id", "object", "role")
ROLES = ("validation", "test")


@dataclass(frozen=True)
class FrameObject:
    """The object a frame shows and that object's role."""

    object: str
    role: str


def read_grouping(path: Path) -> dict[str, FrameObject]:
    """A grouping file: image id -> its object and role. A line that is not three fields, names an
    unknown role, repeats a frame or gives an object a second role is an error naming file and line."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise DatasetError(f"{path}: cannot read the object grouping ({error})") from error
    grouping: dict[str, FrameObject] = {}
    role_of: dict[str, str] = {}
    header_seen = False
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = tuple(field.strip() for field in next(csv.reader([line])))
        if not header_seen:
            if fields != COLUMNS:
                raise DatasetError(f"{path}: line {number}: the header must be {','.join(COLUMNS)!r}, not {line!r}")
            header_seen = True
            continue
        if len(fields) != len(COLUMNS) or not all(fields):
            raise DatasetError(f"{path}: line {number} is not 'image_id,object,role': {line!r}")
        image_id, name, role = fields
        if role not in ROLES:
            raise DatasetError(f"{path}: line {number}: role {role!r} is none of {', '.join(ROLES)}")
        if image_id in grouping:
            raise DatasetError(f"{path}: line {number}: frame {image_id} is listed a second time")
        if role_of.setdefault(name, role) != role:
            raise DatasetError(f"{path}: line {number}: object {name!r} is {role} here, {role_of[name]} before")
        grouping[image_id] = FrameObject(name, role)
    if not header_seen:
        raise DatasetError(f"{path}: no header line {','.join(COLUMNS)!r}")
    return grouping


def group_objects(dataset: GraspDataset, path: Path, role: str | None = None) -> GraspDataset:
    """``dataset`` with each frame's object id taken from the grouping file at ``path`` and only the
    frames whose object plays ``role`` kept (None: every frame); a frame the file does not list is an
    error naming it. Frames its reader skipped stay in its ``skipped``."""
    if role is not None and role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    grouping = read_grouping(path)
    unlisted = [entry for entry in dataset.entries if entry.sample_id not in grouping]
    if unlisted:
        names = ", ".join(f"{entry.sample_id} ({entry.rgb_path})" for entry in unlisted[:5])
        more = f" and {len(unlisted) - 5} more" if len(unlisted) > 5 else ""
        frames = "frame" if len(unlisted) == 1 else "frames"
        raise DatasetError(f"{path}: does not list {frames} {names}{more} of {dataset.root}")
    entries = [
        replace(entry, object_id=grouping[entry.sample_id].object)
        for entry in dataset.entries
        if role is None or grouping[entry.sample_id].role == role
    ]
    chosen = f", the {role} objects' frames" if role else ""
    notes = [*dataset.notes, f"object ids from {path}{chosen}"]
    return replace(dataset, entries=entries, skipped=list(dataset.skipped), notes=notes)
