"""numba's cache folder is named by the kernels' sources, and `mavguide compile` fills it."""
from __future__ import annotations

import os
import subprocess

from conftest import MAVGUIDE, child_env

from mavguide.model.jit import cache_dir, kernel_sources


def _package(root, kernel_body: str):
    (root / "model").mkdir(parents=True)
    (root / "model" / "jit.py").write_text("# the settings\n")
    (root / "model" / "kernel.py").write_text(f"from mavguide.model.jit import jit\n{kernel_body}\n")
    (root / "model" / "caller.py").write_text("from mavguide.model.jit import jit\nfrom . import kernel\n")
    (root / "plain.py").write_text("VALUE = 1\n")
    return root


def test_the_cache_folder_changes_with_any_kernel_source_and_only_with_them(tmp_path):
    """A caller compiled against a callee since edited must not be loaded: an edit of any kernel file
    (the callee here, not the caller) names a new folder, and the old one goes."""
    package = _package(tmp_path / "pkg", "def f(x):\n    return x + 1")
    assert {p.name for p in kernel_sources(package)} == {"kernel.py", "caller.py"}
    first = cache_dir(package)
    assert first.is_dir() and first.parent == package / "__pycache__"
    (package / "plain.py").write_text("VALUE = 2\n")  # no kernel in it: the same folder
    assert cache_dir(package) == first
    (package / "model" / "kernel.py").write_text("from mavguide.model.jit import jit\ndef f(x):\n    return x + 2\n")
    second = cache_dir(package)
    assert second != first and second.is_dir() and not first.exists()


def test_the_project_kernels_are_found():
    names = {p.name for p in kernel_sources()}
    assert {"jit.py", "perturbation.py", "_rk4.py", "_kernels.py", "_plan.py"} <= names


def test_compile_loads_or_compiles_every_step_into_the_projects_folder():
    """`make venv` runs it: each step shown and timed, into the folder the landings load from."""
    env = {key: value for key, value in child_env().items() if key != "NUMBA_CACHE_DIR"}
    out = subprocess.run([*MAVGUIDE, "compile"], capture_output=True, text=True, env=env, timeout=1500)
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"kernels in {cache_dir()}" in out.stderr and "done in" in out.stderr
    assert out.stderr.count(" s\n") >= 4  # each step timed, and the whole
    assert any(name.endswith(".nbc") for _, _, files in os.walk(cache_dir()) for name in files)
