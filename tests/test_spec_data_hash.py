"""A spec's hash covers the controller's shipped gains: a re-tune never resumes stale rows."""

from __future__ import annotations

import hashlib
import shutil
from importlib import resources
from pathlib import Path

import pytest

from experiments import registry
from experiments.spec import RunSpec


@pytest.fixture
def shipped_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The controllers package's data folder, copied; ``resources.files`` points at the copy."""
    real = Path(str(resources.files("controllers")))
    fake = tmp_path / "controllers"
    shutil.copytree(real / "data", fake / "data")
    orig = resources.files
    monkeypatch.setattr(resources, "files", lambda pkg: fake if pkg == "controllers" else orig(pkg))
    return fake / "data"


def test_the_digest_is_the_sha256_of_the_shipped_file(shipped_copy: Path) -> None:
    raw = (shipped_copy / "tuned_pid.json").read_bytes()
    inner = hashlib.sha256(raw).hexdigest()
    expected = hashlib.sha256(b"tuned_pid.json\0" + inner.encode() + b"\0").hexdigest()
    assert registry.controller_data_digest("pid") == expected
    assert registry.controller_data_digest("pdc-article") == ""  # its gains are the article's


def test_a_retune_changes_the_hash_of_that_controllers_specs_only(shipped_copy: Path) -> None:
    pid, pdc = RunSpec(controller="pid", duration=1.0), RunSpec(controller="pdc", duration=1.0)
    h_pid, h_pdc = pid.hash, pdc.hash
    f = shipped_copy / "tuned_pid.json"
    f.write_text(f.read_text().replace('"Ts"', '"Ts" ', 1))  # any byte of the shipped file
    assert RunSpec(controller="pid", duration=1.0).hash != h_pid
    assert RunSpec(controller="pdc", duration=1.0).hash == h_pdc
    # the spec itself (its JSON) is unchanged: only what the controller reads moved
    assert RunSpec(controller="pid", duration=1.0).to_json() == pid.to_json()
