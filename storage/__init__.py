"""Workspace storage of scene3d: the only package that knows about
Zarr, Parquet and paths/URLs.

>>> from storage import Workspace
>>> ws = Workspace("/tmp/ws")                     # or "s3://bucket/ws", None -> $SCENE3D_WORKSPACE
>>> ds = ws.dataset("nyu", create=True)
"""

from .errors import CorruptEntry, DatasetNotFound, EntryNotFound
from .workspace import Dataset, StageOutput, Workspace

__all__ = ["CorruptEntry", "Dataset", "DatasetNotFound", "EntryNotFound", "StageOutput", "Workspace"]
