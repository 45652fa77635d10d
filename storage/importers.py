"""Importers: stream files read by :mod:`scenelib.io` into a workspace dataset.

Both importers validate their inputs before touching the workspace (a bad
file raises ``FileNotFoundError`` / ``ValueError`` naming it, and nothing is
written), then write one image at a time (h5py slices one image; frame folders
are read one by one), each image group committed by its completion marker.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from scenelib.io.frames import find_frame_folders, read_frame_folder
from scenelib.io.nyu import NYULabeled, image_id_of, read_splits
from scenelib.io.nyu3d import find_annotation_files, read_annotation

from .workspace import Workspace
from .zarr_io import check_name

__all__ = ["ImportSummary", "import_frames", "import_nyu"]

#: Called as ``progress(done, total, image_id)`` after each image.
Progress = Callable[[int, int, str], None]


@dataclass
class ImportSummary:
    """What an importer wrote."""

    dataset: str
    n_images: int = 0
    splits: dict[str, int] = field(default_factory=dict)
    n_gt: int = 0
    notes: list[str] = field(default_factory=list)


def import_nyu(ws: Workspace, mat: str, *, splits: str | None = None, annotations: str | None = None,
               dataset: str = "nyu", limit: int | None = None,
               progress: Progress | None = None) -> ImportSummary:
    """Import NYU Depth v2's labelled set into ``dataset``.

    Parameters
    ----------
    ws : Workspace
    mat : str
        ``nyu_depth_v2_labeled.mat`` (MATLAB v7.3 / HDF5).
    splits : str, optional
        NYU's ``splits.mat``; without it every image gets split ``"all"``.
        Indices beyond the file's image count are ignored (noted in the summary).
    annotations : str, optional
        Folder of Guo & Hoiem 3D annotations (``<imageId>_*.mat``): each match
        is stored as the image's ground-truth :class:`SceneModel`.
    dataset : str
        Dataset name (created if absent; images of the same id are replaced).
    limit : int, optional
        Import only the first ``limit`` images.

    Returns
    -------
    ImportSummary
    """
    check_name(dataset, "dataset name")
    ann_files = find_annotation_files(annotations) if annotations else {}
    split_idx = read_splits(splits) if splits else None
    summary = ImportSummary(dataset=dataset)
    with NYULabeled(mat) as nyu:
        n = len(nyu) if limit is None else max(0, min(len(nyu), int(limit)))
        names = nyu.names()
        split_of = np.full(len(nyu), "all" if split_idx is None else "unassigned", dtype=object)
        if split_idx is not None:
            for sp, idx in split_idx.items():
                inside = idx[idx < len(nyu)]
                split_of[inside] = sp
                if len(inside) < len(idx):
                    summary.notes.append(f"{len(idx) - len(inside)} {sp} indices of {splits} are beyond "
                                         f"the {len(nyu)} images of {mat} and were ignored")
            n_un = int(np.sum(split_of[:n] == "unassigned"))
            if n_un:
                summary.notes.append(f"{n_un} images are in neither trainNdxs nor testNdxs (split 'unassigned')")
        ds = None  # created with the first image that reads cleanly
        for i in range(n):
            img = nyu.read(i)
            iid = image_id_of(i)
            gt, ann_attrs = None, {}
            if (i + 1) in ann_files:
                gt, info = read_annotation(ann_files[i + 1], nyu.camera, image_id=iid)
                ann_attrs = {"annotation_file": os.path.basename(info.path),
                             "annotation_convention": info.convention,
                             "annotation_skipped": info.skipped}
                summary.n_gt += 1
            attrs = {"source": "nyu", "nyu_index": i + 1, "scene": img.scene,
                     "instance_classes": {str(k): v for k, v in img.instance_classes.items()},
                     "instance_numbers": {str(k): v for k, v in img.instance_numbers.items()},
                     **ann_attrs}
            if ds is None:
                ds = ws.dataset(dataset, create=True)
                ds.update_attrs({"source": "nyu_depth_v2_labeled", "mat": os.path.abspath(mat),
                                 "splits_file": os.path.abspath(splits) if splits else None,
                                 "label_names": names, "camera": nyu.camera.to_dict()})
            ds.write_image(iid, img.frame, split=str(split_of[i]), gt=gt, attrs=attrs)
            summary.n_images += 1
            summary.splits[str(split_of[i])] = summary.splits.get(str(split_of[i]), 0) + 1
            if progress:
                progress(i + 1, n, iid)
    missing_ann = sorted(k for k in ann_files if k > n)
    if missing_ann:
        summary.notes.append(f"{len(missing_ann)} annotation files name images beyond the {n} imported")
    return summary


def _image_id_for(folder: str) -> str:
    name = os.path.basename(folder.rstrip("/"))
    name = re.sub(r"[^A-Za-z0-9_.\-]", "_", name).lstrip("._-")
    return name or "frame"


def import_frames(ws: Workspace, directory: str, *, dataset: str = "frames", split: str = "all",
                  progress: Progress | None = None) -> ImportSummary:
    """Import folders of ``rgb.png`` + ``depth.png`` (mm) + ``camera.json`` into ``dataset``.

    Parameters
    ----------
    ws : Workspace
    directory : str
        One frame folder, or a folder whose sub-folders are frame folders.
    dataset : str
    split : str
        Split given to every imported frame.

    Notes
    -----
    Every frame is read and checked once before anything is written, so one
    bad frame leaves the workspace untouched. The image id is the folder name;
    ``gravity_rotation_rows`` becomes the frame's gravity prior and is kept in
    the image attrs with the rest of ``camera.json``.
    """
    check_name(dataset, "dataset name")
    check_name(split, "split")
    folders = find_frame_folders(directory)
    ids = [_image_id_for(f) for f in folders]
    dup = {i for i in ids if ids.count(i) > 1}
    if dup:
        raise ValueError(f"frames folder {directory}: several frames map to image id {sorted(dup)[0]!r}")
    for f in folders:  # validation pass: one frame in memory at a time
        read_frame_folder(f)
    summary = ImportSummary(dataset=dataset)
    ds = ws.dataset(dataset, create=True)
    for k, (f, iid) in enumerate(zip(folders, ids)):
        frame, meta = read_frame_folder(f, image_id=iid)
        attrs = {"source": "frames", "folder": f, "camera_json": meta}
        ds.write_image(iid, frame, split=split, attrs=attrs)
        summary.n_images += 1
        summary.splits[split] = summary.splits.get(split, 0) + 1
        if progress:
            progress(k + 1, len(folders), iid)
    return summary
