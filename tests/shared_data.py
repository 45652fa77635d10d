"""Where the tests find the shared real data (`../shared/data` beside the repository, or
``$SCENE3D_SHARED_DATA``); tests that need it skip without it."""

from __future__ import annotations

import os
from pathlib import Path

SHARED = Path(os.environ.get("SCENE3D_SHARED_DATA") or Path(__file__).resolve().parents[1].parent / "shared" / "data")
