"""The kernel cache never keeps a broken library: a compiler that writes garbage, or a cached file cut
short, is logged and the PyTorch fast path used -- not an error in every later run."""
import logging
import shutil
import stat

import pytest

from rlstm_utils.learning import native


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    monkeypatch.setenv("RLSTM_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("RLSTM_NATIVE", raising=False)
    native._library.cache_clear()
    yield tmp_path
    native._library.cache_clear()          # later tests load the real build again


def test_a_compiler_that_writes_a_broken_library_is_not_cached(fresh, monkeypatch, caplog):
    cc = fresh / "brokencc"
    cc.write_text('#!/bin/sh\nwhile [ "$1" != "-o" ]; do shift; done\nprintf garbage > "$2"\n')
    cc.chmod(cc.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("CC", str(cc))
    with caplog.at_level(logging.WARNING, logger="rlstm_utils.learning.native"):
        assert native.library("portable") is None
    assert "native kernels unavailable" in caplog.text and "PyTorch fast path" in caplog.text
    assert not list((fresh / "cache").glob("kernels-*"))


@pytest.mark.heavy
def test_a_cached_library_cut_short_is_removed_and_the_fast_path_used(fresh, caplog):
    target = native.built_path("portable")
    target.parent.mkdir(parents=True)
    target.write_bytes(b"\x7fELF cut short")
    with caplog.at_level(logging.WARNING, logger="rlstm_utils.learning.native"):
        assert native.library("portable") is None
    assert "cannot be loaded" in caplog.text and not target.exists()
    native._library.cache_clear()
    if shutil.which("cc"):
        assert native.library("portable") is not None and target.exists()      # rebuilt on the next use
