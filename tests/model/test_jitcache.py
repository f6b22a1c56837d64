"""``compile_notice``: a call back on the first numba compilation of a block, never on a
kernel that is compiled already or loaded from the disk cache."""

from __future__ import annotations

from pathlib import Path

import numba
import pytest

from underhand_cli.model import CompileStart, compile_notice


def test_calls_back_once_on_the_first_compilation() -> None:
    @numba.njit(cache=False)
    def double(x: float) -> float:
        return 2.0 * x

    @numba.njit(cache=False)
    def triple(x: float) -> float:
        return 3.0 * x

    seen: list[CompileStart] = []
    with compile_notice(seen.append):
        assert double(2.0) == 4.0
        assert triple(2.0) == 6.0
        assert double(2) == 4  # a new signature compiles again: still one call
    assert len(seen) == 1
    assert seen[0].kernel.endswith("double")
    assert seen[0].cache_dir is None
    with compile_notice(seen.append):
        double(5.0)
    assert len(seen) == 1
    triple(1)  # outside a block: no call
    assert len(seen) == 1


def test_a_kernel_loaded_from_the_disk_cache_is_not_a_compilation(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    source = tmp_path / "cached_kernel_for_test.py"
    source.write_text(
        "import numba\n\n\n@numba.njit(cache=True)\ndef square(x):\n    return x * x\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import cached_kernel_for_test as first

    seen: list[CompileStart] = []
    with compile_notice(seen.append):
        assert first.square(3.0) == 9.0
    assert len(seen) == 1
    if not numba.config.CACHE_DIR:  # numba's rule 2: __pycache__ beside a writable source
        assert seen[0].cache_dir == str(tmp_path / "__pycache__")
    # A new process would load it: a fresh dispatcher over the same source does so too.
    fresh = numba.njit(cache=True)(first.square.py_func)
    with compile_notice(seen.append):
        assert fresh(4.0) == 16.0
    assert len(seen) == 1
    assert fresh.stats.cache_hits


def test_importing_the_model_or_the_simulator_does_not_import_numba() -> None:
    """``hands`` and ``info`` need the hand description, not a kernel: the model package
    (and the simulator's, which imports it) load numba only on the first G step."""
    import subprocess
    import sys

    code = (
        "import sys, underhand_cli.model, underhand_cli.sim\n"
        "from underhand_cli.model import load_hand, MotionModel\n"
        "load_hand('model_o'); load_hand('t42')\n"
        "print(sorted(m for m in sys.modules if m == 'numba' or m.startswith('numba.')))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "[]"
