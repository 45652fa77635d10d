"""``import tasks`` binds our ``storage`` package before a Dask worker's spill folder
(also called ``storage/``) can shadow it on ``sys.path``."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def test_storage_not_shadowed_by_a_later_storage_folder_on_sys_path(tmp_path):
    local = tmp_path / "worker-local"
    (local / "storage").mkdir(parents=True)  # what a worker's local directory holds (its spill space)
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    code = textwrap.dedent(f"""
        import sys
        import tasks
        sys.path.insert(0, {str(local)!r})  # the worker adds its local directory later
        from storage import Workspace
        import storage
        assert storage.__file__ and not storage.__file__.startswith({str(local)!r}), storage.__file__
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
