"""The cache on disk (dampstab._cache), the integrators' code as imported
(dampstab.integrators._imported) and their derivations kept on disk.

References: the value computed again with the cache turned off, and sympy's own equality
of the derived expressions.
"""

from __future__ import annotations

import os
import pickle
import stat

import numpy as np
import pytest
import sympy

from dampstab import _cache
from dampstab.integrators import _derive, get


@pytest.fixture
def cache(tmp_path, monkeypatch):
    directory = tmp_path / "cache"
    monkeypatch.setenv("DAMPSTAB_CACHE_DIR", str(directory))
    return directory


def _counting(value):
    calls = []

    def compute():
        calls.append(1)
        return value

    return compute, calls


def test_a_result_is_computed_once_then_read(cache):
    compute, calls = _counting({"a": [1, 2.5]})
    assert _cache.cached("things", "key", compute) == {"a": [1, 2.5]}
    assert _cache.cached("things", "key", compute) == {"a": [1, 2.5]}
    assert len(calls) == 1
    assert _cache.cached("things", "another key", compute) == {"a": [1, 2.5]}
    assert len(calls) == 2
    entries = sorted((cache / "things").iterdir())
    assert len(entries) == 2 and all(p.suffix == ".pickle" for p in entries)  # no .tmp left
    for directory in (cache, cache / "things"):
        assert stat.S_IMODE(directory.stat().st_mode) == 0o700


def test_a_permissive_umask_still_makes_private_directories(cache):
    previous = os.umask(0o002)  # group-writable by default
    try:
        compute, calls = _counting("kept")
        _cache.cached("things", "key", compute)
        assert _cache.cached("things", "key", compute) == "kept"
    finally:
        os.umask(previous)
    assert len(calls) == 1


def test_a_corrupt_entry_is_computed_again_and_replaced(cache):
    compute, calls = _counting(41)
    _cache.cached("things", "key", compute)
    (entry,) = (cache / "things").iterdir()
    entry.write_bytes(b"\x80\x05not a pickle")
    assert _cache.cached("things", "key", compute) == 41
    assert len(calls) == 2
    assert pickle.loads(entry.read_bytes()) == 41


def test_an_empty_setting_turns_the_cache_off(tmp_path, monkeypatch):
    monkeypatch.setenv("DAMPSTAB_CACHE_DIR", "")
    assert _cache.cache_dir() is None
    compute, calls = _counting(7)
    assert _cache.cached("things", "key", compute) == _cache.cached("things", "key", compute)
    assert len(calls) == 2


def test_the_default_directory_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv("DAMPSTAB_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert _cache.cache_dir() == tmp_path / "dampstab"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # ignored, as the spec says
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert _cache.cache_dir() == tmp_path / "home" / ".cache" / "dampstab"


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX permissions")
def test_a_directory_others_may_write_to_is_not_read(cache):
    compute, calls = _counting(3)
    _cache.cached("things", "key", compute)
    (cache / "things").chmod(0o777)  # someone else could have put a pickle there
    assert _cache.cached("things", "key", compute) == 3
    assert len(calls) == 2


def test_an_unwritable_directory_only_means_nothing_is_kept(tmp_path, monkeypatch):
    blocker = tmp_path / "a file"
    blocker.write_text("")
    monkeypatch.setenv("DAMPSTAB_CACHE_DIR", str(blocker / "cache"))
    compute, calls = _counting(5)
    assert _cache.cached("things", "key", compute) == 5
    assert _cache.cached("things", "key", compute) == 5
    assert len(calls) == 2


def test_the_code_as_imported_is_told_from_patched_or_edited_code(monkeypatch):
    from dampstab import integrators
    from dampstab.integrators import _imported, euler

    digest = _imported.unchanged()
    assert digest is not None and len(digest) == 64
    with monkeypatch.context() as patch:
        patch.setattr(integrators, "solve_stage", lambda *a, **k: None)  # a patched stage
        assert _imported.unchanged() is None
    assert _imported.unchanged() == digest
    with monkeypatch.context() as patch:
        patch.setattr(euler.SymplecticEuler, "step", lambda self, p, s, h: s)  # a patched step
        assert _imported.unchanged() is None
    with monkeypatch.context() as patch:
        patch.setattr(_derive, "_increment_forms", lambda g: None)  # the derivation's own code
        assert _imported.unchanged() is None
    with monkeypatch.context() as patch:  # a source file edited since the import
        text, stats, spaces = _imported._state
        edited = {path: (mtime + 1, size) for path, (mtime, size) in stats.items()}
        patch.setattr(_imported, "_state", (text, edited, spaces))
        assert _imported.unchanged() is None
    assert _imported.unchanged() == digest


@pytest.mark.parametrize("name", ["newmark", "rk4", "bdf2", "symplectic_euler"])
def test_a_derivation_read_back_is_the_one_derived(cache, monkeypatch, name):
    integrator = get(name)
    cls = type(integrator)
    p, q = np.array([-0.3, -2.0, -1e6]), np.array([-0.1, -0.5, -3.0])

    def derived_analysis():
        _derive._analysis.cache_clear()
        return _derive._class_derivation(cls), _derive.analysis(integrator).matrix(p, q)

    def derived():
        _derive._class_derivation.cache_clear()
        return derived_analysis()

    first, first_g = derived()  # derived and written
    assert any((cache / "derivations").iterdir())
    _derive._class_derivation.cache_clear()
    with monkeypatch.context() as patch:  # read back: sympy cannot derive it now

        def refused(*args, **kwargs):
            raise AssertionError("derived, not read back")

        patch.setattr(sympy, "cancel", refused)
        read = _derive._class_derivation(cls)
    _, read_g = derived_analysis()
    monkeypatch.setenv("DAMPSTAB_CACHE_DIR", "")
    fresh, fresh_g = derived()  # the reference: derived with the cache off
    assert read is not first and read is not fresh
    for d in (first, read):
        assert d.symbols == fresh.symbols
        assert d.matrix == fresh.matrix
        assert d.increment_forms == fresh.increment_forms
        assert d.determinant == fresh.determinant
        assert d.stability == fresh.stability
    np.testing.assert_array_equal(read_g, fresh_g)
    np.testing.assert_array_equal(first_g, fresh_g)


def test_classes_outside_the_package_are_derived_every_time(cache):
    from dampstab.integrators.euler import ForwardEuler

    class Local(ForwardEuler):  # a test's class: its name and file say too little
        pass

    compute, calls = _counting("derived")
    assert _derive._on_disk(Local, "x", compute) == "derived"
    assert _derive._on_disk(Local, "x", compute) == "derived"
    assert len(calls) == 2 and not (cache / "derivations").exists()
