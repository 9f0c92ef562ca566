"""The model fingerprint names each file relative to the package root (a moved or cloned
results folder keeps its key) and vouches for the files' bytes."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

from experiments import provenance

ROOT = Path(__file__).resolve().parents[1]


def test_the_model_fingerprint_is_a_hand_built_sha256_of_relative_names_and_bytes():
    """Independent of the module: SHA-256 over ``relative/name NUL bytes NUL`` of the model
    folders' XML files (the arm's folder sorts before the parallelogram's)."""
    h = hashlib.sha256()
    for folder in ("models/arm", "models/parallelogram"):
        for p in sorted((ROOT / folder).glob("*.xml")):
            h.update(p.relative_to(ROOT).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    assert provenance.model_fingerprint() == h.hexdigest()[:16]


def test_the_same_model_in_another_folder_has_the_same_fingerprint(tmp_path, monkeypatch):
    """Two copies of the model files under two other roots (two clones): one fingerprint, the
    package's own; an edit of one copy changes that copy's fingerprint only."""
    real = provenance.model_fingerprint()
    files = provenance._model_files()
    prints = {}
    for clone in ("a", "b/deeper"):
        root = tmp_path / clone
        copies = []
        for f in files:
            dst = root / f.relative_to(ROOT)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, dst)
            copies.append(dst)
        monkeypatch.setattr(provenance, "_ROOT", root, raising=False)
        monkeypatch.setattr(provenance, "_model_files", lambda copies=copies: copies)
        prints[clone] = provenance.model_fingerprint()
        assert prints[clone] == real
        robot = next(c for c in copies if c.name == "robot.xml")
        robot.write_text(robot.read_text() + "<!-- edited -->\n")
        assert provenance.model_fingerprint() != real


def test_a_model_file_added_or_edited_inside_one_process_is_seen(tmp_path, monkeypatch):
    """The walk of the model folders is kept between calls, but a file added to a folder (or
    to a sub-folder), edited or removed changes the fingerprint at the next call, and an
    untouched folder keeps it: a SHA-256 built here over the files present each time."""
    folder = tmp_path / "models" / "robot"
    (folder / "assets").mkdir(parents=True)
    (folder / "robot.xml").write_text("<mujoco/>")
    monkeypatch.setattr(provenance, "_ROOT", tmp_path)
    monkeypatch.setattr(provenance, "_model_folders", lambda: (folder,))
    monkeypatch.setattr(provenance, "_walk", ((), (), []))

    def expected() -> str:
        h = hashlib.sha256()
        for p in sorted(p for p in folder.rglob("*") if p.suffix in (".xml", ".stl")):
            h.update(p.relative_to(tmp_path).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
        return h.hexdigest()[:16]

    first = provenance.model_fingerprint()
    assert first == expected() and provenance.model_fingerprint() == first
    (folder / "assets" / "part.stl").write_bytes(b"solid part")
    second = provenance.model_fingerprint()
    assert second == expected() != first
    (folder / "assets" / "part.stl").unlink()
    assert provenance.model_fingerprint() == first
