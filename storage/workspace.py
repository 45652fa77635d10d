"""The scene3d workspace: datasets, stage outputs and models in
Zarr 3, metric / run / error rows in Parquet, reports as files.

::

    <workspace>/store.zarr/datasets/{dataset}/{image_id}/  rgb, depth, depth_raw, labels, instances, gt/...
    <workspace>/store.zarr/outputs/{stage}/{key}/           one stage output, stored once under its key
    <workspace>/store.zarr/models/{model_id}/{name}/
    <workspace>/store.zarr/runs/{run_id}/{image_id}/{stage}/  (older workspaces; migrated to outputs/)
    <workspace>/metrics/run_id=.../*.parquet
    <workspace>/runs/run_id=.../*.parquet                   one row per attempt of a run
    <workspace>/errors/run_id=.../*.parquet
    <workspace>/manifests/run_id=.../*.parquet              (image, stage, key) each run used
    <workspace>/reports/

Completion markers: a group (image, stage output, model part) counts only once
its marker attribute is written, *after* all its arrays. Writers replace only
the one group they write, so several processes may write different images,
stages or models of one store at once.

Stage outputs are content-addressed: the group of an output is named by its key
(the hash of config, inputs, image, code and models), so every run whose key
matches reuses it, and a run's manifest says which outputs it used. An output is
written under ``tmp/`` and renamed into place (on a local workspace an atomic
``rename``); when two processes compute the same key at once, one rename wins and
the other process discards its copy.
"""

from __future__ import annotations

import datetime as _dt
import os
import threading
from dataclasses import dataclass, field
from typing import Any, Mapping

import fsspec
import numpy as np
import pyarrow as pa

from scenelib.camera import Camera
from scenelib.jsonsafe import to_jsonable
from scenelib.scene import Frame, SceneModel

from . import tables
from .errors import CorruptEntry, DatasetNotFound, EntryNotFound
from .zarr_io import StoreHandle, array_names, check_name, now_utc, read_array, write_arrays

__all__ = ["Dataset", "GcReport", "StageOutput", "Workspace", "FRAME_ARRAYS", "IMAGE_FORMAT"]

IMAGE_FORMAT = "scene3d.image/1"
#: Arrays of a :class:`Frame` stored under their attribute names.
FRAME_ARRAYS = ("rgb", "depth", "depth_raw", "labels", "instances")
_MARKER = "_complete"
_GT = "gt"
_RESERVED = set(FRAME_ARRAYS) | {_GT}
_OUTPUTS = "outputs"
_LEGACY_RUNS = "runs"
#: metric / error / manifest columns compared by the tidy merge (equal rows are not rewritten)
_METRIC_COMPARE = ("dataset", "split", "value", "num", "den", "config_hash", "code_version")
_ERROR_COMPARE = ("message",)
_MANIFEST_COMPARE = ("key", "status")
#: a ``running`` attempt younger than this protects every output written since it started from gc
_RUNNING_GRACE = _dt.timedelta(hours=24)


@dataclass
class GcReport:
    """What :meth:`Workspace.collect_garbage` kept and removed (or would remove)."""

    kept_runs: list[str]
    referenced: int
    removed: list[tuple[str, str]] = field(default_factory=list)
    removed_bytes: int = 0
    kept_outputs: int = 0
    kept_bytes: int = 0
    dry_run: bool = False


class Workspace:
    """A scene3d workspace on a local folder or any fsspec URL.

    Parameters
    ----------
    url : str, optional
        Local folder or fsspec URL (``s3://bucket/ws``, ``memory://ws``, ``file:///...``).
        ``None`` means ``$SCENE3D_WORKSPACE``, else ``./workspace``.
    create : bool
        Whether a workspace that does not exist yet may be created (default).
        The folder is made by the first write, never by opening or reading, so
        a read-only command given a mistyped location creates nothing.
        ``False``: a ``FileNotFoundError`` for a workspace that does not exist.
    """

    def __init__(self, url: str | None = None, *, create: bool = True) -> None:
        url = url or os.environ.get("SCENE3D_WORKSPACE") or os.path.abspath("workspace")
        url = str(url)
        if "://" not in url:
            url = os.path.abspath(os.path.expanduser(url))
        self.url = url.rstrip("/") or url
        self.fs, self.root = fsspec.core.url_to_fs(self.url)
        self.root = self.root.rstrip("/")
        if self.fs.exists(self.root):
            if not self.fs.isdir(self.root):
                raise ValueError(f"workspace {self.url} exists but is not a folder")
        elif not create:
            raise FileNotFoundError(f"workspace {self.url} does not exist")
        self.store = StoreHandle(self.fs, f"{self.root}/store.zarr", self._url_of("store.zarr"))
        self._lock = threading.Lock()
        self._manifests: dict[str, tuple[tuple[str, ...], dict[tuple[str, str], str]]] = {}

    def __repr__(self) -> str:
        return f"Workspace({self.url!r})"

    def _url_of(self, rel: str) -> str:
        return f"{self.url}/{rel}"

    def _path_of(self, rel: str) -> str:
        return f"{self.root}/{rel}"

    # -- datasets -------------------------------------------------------------------
    def list_datasets(self) -> list[str]:
        """Names of the datasets in the workspace, sorted."""
        return [n for n in self.store.child_names("datasets")
                if self.store.group_exists(f"datasets/{n}")]

    def dataset(self, name: str, create: bool = False) -> "Dataset":
        """The dataset ``name``.

        Raises
        ------
        DatasetNotFound
            If it does not exist and ``create`` is false.
        """
        check_name(name, "dataset name")
        path = f"datasets/{name}"
        if not self.store.group_exists(path):
            if not create:
                raise DatasetNotFound(name, self.list_datasets(), self.url)
            self.store.require_group(path, attributes={"name": name, "format": "scene3d.dataset/1",
                                                       "created_at": now_utc().isoformat()})
        return Dataset(self, name)

    def delete_dataset(self, name: str) -> None:
        """Remove a dataset and all its images."""
        if name not in self.list_datasets():
            raise DatasetNotFound(name, self.list_datasets(), self.url)
        self.store.delete(f"datasets/{name}")

    # -- stage outputs ----------------------------------------------------------------
    def output(self, stage: str, key: str, image_id: str = "") -> "StageOutput":
        """The content-addressed output of ``stage`` under ``key`` (shared by every run);
        ``image_id``, if given, names the image in messages and in the marker written."""
        check_name(stage, "stage name")
        check_name(key, "stage key")
        what = f"image {image_id}: stage {stage}: output {key}" if image_id else f"stage {stage}: output {key}"
        return StageOutput(self, f"{_OUTPUTS}/{stage}/{key}", what=what, image_id=image_id, atomic=True)

    def stage(self, run_id: str, image_id: str, stage: str) -> "StageOutput":
        """The output one stage of one image had in run ``run_id``: the content-addressed
        output its manifest names, else (a workspace of the older layout, or a slot
        written directly) ``runs/{run_id}/{image_id}/{stage}``."""
        check_name(run_id, "run id")
        check_name(image_id, "image id")
        check_name(stage, "stage name")
        key = self._manifest_index(run_id).get((image_id, stage))
        if key is not None:
            out = self.output(stage, key, image_id)
            out.what = f"run {run_id}: image {image_id}: stage {stage}"
            return out
        return StageOutput(self, f"{_LEGACY_RUNS}/{run_id}/{image_id}/{stage}",
                           what=f"run {run_id}: image {image_id}: stage {stage}", image_id=image_id)

    def list_stage_runs(self) -> list[str]:
        """Run ids with stage outputs: those with a manifest and those of the older layout."""
        legacy = self.store.child_names(_LEGACY_RUNS)
        return sorted(set(legacy) | set(tables.partitions(self.fs, self._path_of("manifests"))))

    def list_outputs(self) -> list[tuple[str, str]]:
        """Every stored (stage, key), sorted."""
        return [(st, k) for st in self.store.child_names(_OUTPUTS) for k in self.store.child_names(f"{_OUTPUTS}/{st}")]

    def _manifest_index(self, run_id: str) -> dict[tuple[str, str], str]:
        files = tuple(tables.partition_files(self.fs, self._path_of("manifests"), run_id))
        with self._lock:
            hit = self._manifests.get(run_id)
            if hit is not None and hit[0] == files:
                return hit[1]
        index: dict[tuple[str, str], str] = {}
        if files:
            t = self.read_manifest(run_id)
            for i, s_, k in zip(t["image_id"].to_pylist(), t["stage"].to_pylist(), t["key"].to_pylist()):
                index[(i, s_)] = k
        with self._lock:
            self._manifests[run_id] = (files, index)
        return index

    def write_manifest_rows(self, rows: list[dict], *, run_id: str, tidy: bool = False) -> int:
        """Record which output each (image, stage) of ``run_id`` used: rows ``image_id, stage,
        key, status, computed, attempt``. ``tidy``: merge into the partition's one file
        (rows equal on key and status are not rewritten); else append a file. Returns the
        rows written."""
        rid = check_name(run_id, "run id")
        if tidy:
            return tables.upsert(self.fs, self._path_of("manifests"), tables.MANIFESTS, rows, run_id=rid,
                                 compare=_MANIFEST_COMPARE)
        return tables.write_rows(self.fs, self._path_of("manifests"), tables.MANIFESTS, rows, run_id=rid)

    def read_manifest(self, run_ids: list[str] | str | None = None) -> pa.Table:
        """The manifest rows (latest per run, image, stage) of some runs, or of every run."""
        return tables.read_rows(self.fs, self._path_of("manifests"), tables.MANIFESTS, run_ids)

    def migrate_legacy_outputs(self) -> int:
        """Move the stage outputs of the older layout (``runs/{run_id}/{image_id}/{stage}``,
        one copy per run) to the content-addressed ``outputs/{stage}/{key}``, recording each
        in its run's manifest; returns how many were moved or found already there.

        Idempotent and safe to interrupt: the manifest rows are written before the moves,
        an output already stored under its key is kept and the duplicate removed, failed
        or unmarked (interrupted) outputs are dropped.
        """
        n = 0
        for run_id in self.store.child_names(_LEGACY_RUNS):
            entries: list[tuple[str, str, dict]] = []
            for image_id in self.store.child_names(f"{_LEGACY_RUNS}/{run_id}"):
                for stage in self.store.child_names(f"{_LEGACY_RUNS}/{run_id}/{image_id}"):
                    path = f"{_LEGACY_RUNS}/{run_id}/{image_id}/{stage}"
                    try:
                        m = StageOutput(self, path, what=path).marker()
                    except CorruptEntry:
                        m = None
                    entries.append((image_id, stage, m or {}))
            good = [(i, st, m) for i, st, m in entries if m.get("status") == "ok" and m.get("key")]
            if good:
                self.write_manifest_rows([{"image_id": i, "stage": st, "key": str(m["key"]), "status": "ok",
                                           "computed": True, "attempt": "migrated",
                                           "created_at": m.get("written_at")} for i, st, m in good],
                                         run_id=run_id, tidy=True)
            for image_id, stage, m in entries:
                src = f"{_LEGACY_RUNS}/{run_id}/{image_id}/{stage}"
                if m.get("status") == "ok" and m.get("key"):
                    key = str(m["key"])
                    dst = self.output(stage, key, image_id)
                    if dst.marker() is None or dst.marker().get("status") != "ok":
                        self.store.publish(src, dst.path, replace=lambda attrs: not _ok(attrs))
                    n += 1
                self.store.delete(src)
            self.store.delete(f"{_LEGACY_RUNS}/{run_id}")
        if not self.store.child_names(_LEGACY_RUNS):
            self.store.delete(_LEGACY_RUNS)
        return n

    def collect_garbage(self, keep_runs: int | None = None, *, dry_run: bool = False) -> GcReport:
        """Remove the stage outputs no kept run references.

        Kept runs: the ``keep_runs`` runs whose latest attempt started last (``None``: every
        run), plus every run with a ``running`` attempt started in the last 24 hours (its
        manifest may still be growing: everything written since it started is kept too).
        Outputs of the older layout are migrated first. Returns a :class:`GcReport`;
        ``dry_run`` removes nothing.
        """
        if keep_runs is not None and keep_runs < 0:
            raise ValueError(f"--keep-runs must be >= 0, got {keep_runs}")
        if not dry_run:
            self.migrate_legacy_outputs()
        runs = self.read_runs().to_pylist()
        latest: dict[str, Any] = {}
        for r in runs:
            t = r.get("started_at") or r.get("updated_at")
            if r["run_id"] not in latest or (t is not None and (latest[r["run_id"]] is None or t > latest[r["run_id"]])):
                latest[r["run_id"]] = t
        manifest_runs = set(tables.partitions(self.fs, self._path_of("manifests")))
        for rid in manifest_runs - set(latest):
            latest[rid] = None  # a manifest without a runs row: oldest
        low = _dt.datetime.min.replace(tzinfo=_dt.timezone.utc)
        order = sorted(latest, key=lambda rid: (latest[rid] or low, rid), reverse=True)
        kept = order if keep_runs is None else order[:keep_runs]
        now = now_utc()
        running_since = [r["started_at"] for r in runs if r.get("status") == "running" and r.get("started_at")
                         and now - r["started_at"] < _RUNNING_GRACE]
        kept = sorted(set(kept) | {r["run_id"] for r in runs if r.get("status") == "running"
                                    and r.get("started_at") in running_since})
        protect_after = min(running_since) if running_since else None
        ref = self.read_manifest(sorted(set(kept) & manifest_runs)) if set(kept) & manifest_runs else None
        referenced = set() if ref is None else set(zip(ref["stage"].to_pylist(), ref["key"].to_pylist()))
        report = GcReport(kept_runs=kept, referenced=len(referenced), dry_run=dry_run)
        for stage, key in self.list_outputs():
            size = self.store.size(f"{_OUTPUTS}/{stage}/{key}")
            keep = (stage, key) in referenced
            if not keep and protect_after is not None:
                m = self.output(stage, key).marker()
                written = _parse_time(m.get("written_at")) if m else None
                keep = written is None or written >= protect_after
            if keep:
                report.kept_outputs += 1
                report.kept_bytes += size
                continue
            report.removed.append((stage, key))
            report.removed_bytes += size
            if not dry_run:
                self.store.delete(f"{_OUTPUTS}/{stage}/{key}")
        if not dry_run:
            self.store.clear_tmp(older_than=_dt.timedelta(hours=1))
        return report

    # -- models ---------------------------------------------------------------------
    def save_model(self, model_id: str, name: str, arrays: Mapping[str, np.ndarray], meta: Mapping) -> None:
        """Store one part ``name`` of trained model ``model_id`` as arrays + JSON attrs (no pickle)."""
        check_name(model_id, "model id")
        check_name(name, "model part name")
        out = StageOutput(self, f"models/{model_id}/{name}", what=f"model {model_id}: {name}")
        out.write(arrays, dict(meta), key=f"{model_id}/{name}", seconds=0.0)

    def load_model(self, model_id: str, name: str) -> tuple[dict[str, np.ndarray], dict]:
        """Arrays and metadata of a stored model part.

        Raises
        ------
        EntryNotFound
            If the model part is absent or was never completely written.
        """
        check_name(model_id, "model id")
        check_name(name, "model part name")
        if not self.has_model(model_id, name):
            have = self.list_models()
            raise EntryNotFound(f"model {model_id!r} has no complete part {name!r} in workspace "
                                f"{self.url} (models: {', '.join(have) or 'none'})")
        return StageOutput(self, f"models/{model_id}/{name}", what=f"model {model_id}: {name}").read()

    def has_model(self, model_id: str, name: str) -> bool:
        """Whether model part ``model_id/name`` is completely stored."""
        check_name(model_id, "model id")
        check_name(name, "model part name")
        m = StageOutput(self, f"models/{model_id}/{name}", what=f"model {model_id}: {name}").marker()
        return m is not None and m.get("status") == "ok"

    def list_models(self) -> list[str]:
        """Model ids that have at least one completely stored part, sorted."""
        out = []
        for mid in self.store.child_names("models"):
            if any(self.has_model(mid, n) for n in self.store.child_names(f"models/{mid}")):
                out.append(mid)
        return out

    def model_parts(self, model_id: str) -> list[str]:
        """Names of the completely stored parts of ``model_id``."""
        return [n for n in self.store.child_names(f"models/{check_name(model_id, 'model id')}")
                if self.has_model(model_id, n)]

    # -- Parquet tables -------------------------------------------------------------
    def write_metric_rows(self, rows: list[dict], *, run_id: str) -> int:
        """Append metric rows of ``run_id`` (atomic file; idempotent on
        ``(run_id, image_id, method, family, metric)`` — readers keep the latest).

        Returns the number of rows written.
        """
        return tables.write_rows(self.fs, self._path_of("metrics"), tables.METRICS, rows,
                                 run_id=check_name(run_id, "run id"))

    def merge_metric_rows(self, rows: list[dict], *, run_id: str) -> int:
        """Merge metric rows into the partition of ``run_id`` and leave it tidy: one file, one
        row per ``(image_id, method, family, metric)``. Rows equal to the stored ones
        (value, num, den, config hash, code version) are not rewritten: a re-run that
        changes nothing writes nothing. Returns the rows added or changed."""
        return tables.upsert(self.fs, self._path_of("metrics"), tables.METRICS, rows,
                             run_id=check_name(run_id, "run id"), compare=_METRIC_COMPARE)

    def read_metrics(self, run_ids: list[str] | str | None = None) -> pa.Table:
        """All metric rows (optionally of some runs), deduplicated: latest ``created_at`` wins."""
        return tables.read_rows(self.fs, self._path_of("metrics"), tables.METRICS, run_ids)

    def compact_metrics(self, run_id: str) -> int:
        """Rewrite the metric partition of ``run_id`` as one deduplicated file (atomic rename
        over the previous one); return its row count."""
        return tables.compact(self.fs, self._path_of("metrics"), tables.METRICS,
                              check_name(run_id, "run id"))

    def write_run_record(self, record: dict) -> None:
        """Write (or update: the latest write wins) the row of one attempt of a run,
        keyed by ``run_id`` and ``attempt`` (see :data:`storage.tables.RUNS`)."""
        run_id = check_name(record.get("run_id", ""), "run record 'run_id'")
        tables.write_rows(self.fs, self._path_of("runs"), tables.RUNS, [record], run_id=run_id)

    def read_runs(self) -> pa.Table:
        """One row per attempt of every run (the latest record written for it). Rows of older
        workspaces (one per run, no ``attempt``) read with the missing columns null."""
        return tables.read_rows(self.fs, self._path_of("runs"), tables.RUNS, None)

    def compact_runs(self, run_id: str) -> int:
        """Rewrite the runs partition of ``run_id`` as one file (one row per attempt)."""
        return tables.compact(self.fs, self._path_of("runs"), tables.RUNS, check_name(run_id, "run id"))

    def write_errors(self, rows: list[dict], *, run_id: str) -> int:
        """Append error rows ``(image_id, stage, message)`` of ``run_id``."""
        return tables.write_rows(self.fs, self._path_of("errors"), tables.ERRORS, rows,
                                 run_id=check_name(run_id, "run id"))

    def merge_errors(self, rows: list[dict], *, run_id: str) -> int:
        """Merge error rows into the partition of ``run_id``, leaving it tidy (see
        :meth:`merge_metric_rows`); returns the rows added or changed."""
        return tables.upsert(self.fs, self._path_of("errors"), tables.ERRORS, rows,
                             run_id=check_name(run_id, "run id"), compare=_ERROR_COMPARE)

    def read_errors(self, run_ids: list[str] | str | None = None) -> pa.Table:
        """Error rows (latest per run/image/stage)."""
        return tables.read_rows(self.fs, self._path_of("errors"), tables.ERRORS, run_ids)

    def query(self, sql: str) -> pa.Table:
        """Run DuckDB SQL over the views ``metrics``, ``runs`` and ``errors`` (deduplicated)."""
        import duckdb

        con = duckdb.connect()
        try:
            for view, table in (("metrics", self.read_metrics()), ("runs", self.read_runs()),
                                ("errors", self.read_errors())):
                con.register(view, table)
            rel = con.sql(sql)
            if rel is None:  # a statement without a result (e.g. SET)
                return pa.table({})
            return rel.to_arrow_table() if hasattr(rel, "to_arrow_table") else rel.arrow()
        finally:
            con.close()

    # -- reports --------------------------------------------------------------------
    @property
    def reports_dir(self) -> str:
        """Folder (local path or URL) for HTML dashboards; created on first access."""
        self.fs.makedirs(self._path_of("reports"), exist_ok=True)
        return self._url_of("reports") if "://" in self.url else self._path_of("reports")


class Dataset:
    """One dataset of a workspace: images, each a Zarr group with a completion marker."""

    def __init__(self, ws: Workspace, name: str) -> None:
        self.ws = ws
        self.name = name
        self._path = f"datasets/{name}"

    def __repr__(self) -> str:
        return f"Dataset({self.name!r} in {self.ws.url!r})"

    def _img(self, image_id: str) -> str:
        return f"{self._path}/{check_name(image_id, 'image id')}"

    def _what(self, image_id: str) -> str:
        return f"dataset {self.name}: image {image_id}"

    # -- dataset-level attributes ----------------------------------------------------
    @property
    def attrs(self) -> dict:
        """Dataset-level attributes (e.g. class names of a labelled dataset)."""
        return self.ws.store.group_attrs(self._path, what=f"dataset {self.name}") or {}

    def update_attrs(self, attrs: Mapping[str, Any]) -> None:
        """Merge ``attrs`` into the dataset attributes (call from one process only)."""
        g = self.ws.store.require_group(self._path)
        g.attrs.update(to_jsonable(dict(attrs)))

    # -- writing --------------------------------------------------------------------
    def write_image(self, image_id: str, frame: Frame, *, split: str, gt: SceneModel | None = None,
                    extra: Mapping[str, np.ndarray] | None = None, attrs: Mapping | None = None) -> None:
        """Store one image (replacing an earlier version of the same id only).

        Parameters
        ----------
        image_id : str
            Path-safe id, unique in the dataset.
        frame : Frame
            ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres, optional
            ``depth_raw``, ``labels``, ``instances``; ``gravity`` goes to attrs.
        split : str
            ``"train"``, ``"test"`` … — what :meth:`image_ids` filters on.
        gt : SceneModel, optional
            Complete 3D ground truth, stored under ``gt/`` (meshes as arrays).
        extra : dict of str to ndarray, optional
            More per-image arrays (``depth_clean``, ``categories`` …).
        attrs : dict, optional
            JSON-able attributes merged into :meth:`image_attrs`.

        Notes
        -----
        Order: old group removed, arrays written, then the completion marker.
        An interrupted write leaves a group without marker, which readers ignore.
        """
        what = self._what(image_id)
        if not isinstance(frame, Frame):
            raise ValueError(f"{what}: frame must be a scenelib Frame, got {type(frame).__name__}")
        check_name(split, f"{what}: split")
        extra = dict(extra or {})
        clash = _RESERVED.intersection(extra)
        if clash:
            raise ValueError(f"{what}: extra arrays may not be named {sorted(clash)} (reserved)")
        arrays = {n: getattr(frame, n) for n in FRAME_ARRAYS if getattr(frame, n) is not None}
        arrays.update(extra)
        user_attrs = to_jsonable(dict(attrs or {}))
        meta = {**user_attrs, "format": IMAGE_FORMAT, "image_id": image_id, "dataset": self.name,
                "split": split, "camera": frame.camera.to_dict(), "shape": list(frame.depth.shape)}
        if frame.gravity is not None:
            meta["gravity"] = np.asarray(frame.gravity, dtype=float).reshape(3).tolist()
        # Validate the GT before anything is touched.
        gt_arrays, gt_attrs = _scene_to_store(gt) if gt is not None else (None, None)
        g = self.ws.store.fresh_group(self._img(image_id), attributes=meta)
        names = write_arrays(g, arrays, what=what)
        if gt_arrays is not None:
            gg = g.create_group(_GT, attributes=gt_attrs)
            write_arrays(gg, gt_arrays, what=f"{what}: gt")
        g.attrs.update({_MARKER: {"written_at": now_utc().isoformat(), "arrays": names,
                                  "gt": gt is not None}})

    def delete_image(self, image_id: str) -> None:
        """Remove one image."""
        self.ws.store.delete(self._img(image_id))

    # -- reading --------------------------------------------------------------------
    def _complete_attrs(self, image_id: str) -> dict:
        attrs = self.ws.store.group_attrs(self._img(image_id), what=self._what(image_id))
        if attrs is None:
            raise EntryNotFound(f"{self._what(image_id)} does not exist")
        if _MARKER not in attrs:
            raise EntryNotFound(f"{self._what(image_id)} is incomplete (no completion marker; "
                                "an interrupted write?)")
        return attrs

    def image_ids(self, split: str | None = None) -> list[str]:
        """Ids of the COMPLETE images (marker written), optionally of one split, sorted."""
        out = []
        for iid in self.ws.store.child_names(self._path):
            try:
                attrs = self.ws.store.group_attrs(f"{self._path}/{iid}", what=self._what(iid))
            except CorruptEntry:
                continue
            if attrs is None or _MARKER not in attrs:
                continue
            if split is None or attrs.get("split") == split:
                out.append(iid)
        return out

    def splits(self) -> dict[str, int]:
        """Number of complete images per split."""
        counts: dict[str, int] = {}
        for iid in self.ws.store.child_names(self._path):
            try:
                attrs = self.ws.store.group_attrs(f"{self._path}/{iid}", what=self._what(iid))
            except CorruptEntry:
                continue
            if attrs and _MARKER in attrs:
                counts[attrs.get("split", "")] = counts.get(attrs.get("split", ""), 0) + 1
        return dict(sorted(counts.items()))

    def __len__(self) -> int:
        return len(self.image_ids())

    def __contains__(self, image_id: str) -> bool:
        try:
            self._complete_attrs(image_id)
            return True
        except (EntryNotFound, CorruptEntry, ValueError):
            return False

    def image_attrs(self, image_id: str) -> dict:
        """Attributes of a complete image: ``split``, ``camera`` (dict), ``shape``, optional
        ``gravity``, plus those given to :meth:`write_image` (the marker is not included)."""
        attrs = dict(self._complete_attrs(image_id))
        attrs.pop(_MARKER, None)
        return attrs

    def image_version(self, image_id: str) -> str:
        """When the complete image was (last) written: changes whenever it is rewritten,
        even with identical attributes."""
        return str(self._complete_attrs(image_id)[_MARKER].get("written_at", ""))

    def array_names(self, image_id: str) -> list[str]:
        """Names of the per-image arrays (frame arrays and extras; not the GT)."""
        return sorted(self._complete_attrs(image_id)[_MARKER].get("arrays", []))

    def has_array(self, image_id: str, name: str) -> bool:
        """Whether a complete image holds array ``name``."""
        try:
            return name in self._complete_attrs(image_id)[_MARKER].get("arrays", [])
        except EntryNotFound:
            return False

    def _group(self, image_id: str):
        try:
            return self.ws.store.open_group(self._img(image_id))
        except Exception as e:
            raise CorruptEntry(f"{self._what(image_id)}: group cannot be opened ({e})",
                               image_id=image_id) from None

    def read_array(self, image_id: str, name: str) -> np.ndarray:
        """One array of a complete image.

        Raises
        ------
        EntryNotFound
            Image incomplete/absent or no such array.
        CorruptEntry
            A chunk or the metadata of the array cannot be decoded; names image and array.
        """
        attrs = self._complete_attrs(image_id)
        if name not in attrs[_MARKER].get("arrays", []):
            raise EntryNotFound(f"{self._what(image_id)} has no array {name!r} "
                                f"(has {', '.join(attrs[_MARKER].get('arrays', []))})")
        return read_array(self._group(image_id), name, what=self._what(image_id), image_id=image_id)

    def read_frame(self, image_id: str) -> Frame:
        """The :class:`Frame` of a complete image (with labels/instances/gravity if stored)."""
        attrs = self._complete_attrs(image_id)
        stored = set(attrs[_MARKER].get("arrays", []))
        g = self._group(image_id)
        what = self._what(image_id)
        arrs = {n: read_array(g, n, what=what, image_id=image_id) for n in FRAME_ARRAYS if n in stored}
        try:
            cam = Camera.from_dict(attrs["camera"])
        except (KeyError, TypeError, ValueError) as e:
            raise CorruptEntry(f"{what}: attribute 'camera' is invalid ({e})", image_id=image_id,
                               array="camera") from None
        grav = attrs.get("gravity")
        return Frame(rgb=arrs["rgb"], depth=arrs["depth"], camera=cam, depth_raw=arrs.get("depth_raw"),
                     labels=arrs.get("labels"), instances=arrs.get("instances"), image_id=image_id,
                     gravity=None if grav is None else np.asarray(grav, dtype=float))

    def read_gt(self, image_id: str) -> SceneModel | None:
        """The ground-truth :class:`SceneModel` of an image, or ``None`` if it has none."""
        attrs = self._complete_attrs(image_id)
        if not attrs[_MARKER].get("gt"):
            return None
        g = self._group(image_id)
        what = f"{self._what(image_id)}: gt"
        try:
            gg = g[_GT]
            gt_attrs = dict(gg.attrs)
        except Exception as e:
            raise CorruptEntry(f"{what}: group cannot be opened ({e})", image_id=image_id,
                               array=_GT) from None
        arrays = {n: read_array(gg, n, what=what, image_id=image_id) for n in array_names(gg)}
        try:
            return _scene_from_store(arrays, gt_attrs)
        except (KeyError, ValueError, IndexError) as e:
            raise CorruptEntry(f"{what}: stored scene is invalid ({e})", image_id=image_id,
                               array=_GT) from None


class StageOutput:
    """Arrays + attrs of one stage of one image in one run, with a completion marker.

    The marker is ``{"key", "status": "ok"|"failed", "seconds", "message", "written_at"}``;
    it is written last. A marker is valid for a caller only if its key equals
    the key the caller computed (:meth:`is_done`).
    """

    def __init__(self, ws: Workspace, path: str, *, what: str, image_id: str = "", atomic: bool = False) -> None:
        self.ws = ws
        self.path = path
        self.what = what
        self.image_id = image_id
        #: written under ``tmp/`` and renamed into place; an ``ok`` output already there is kept
        self.atomic = atomic

    def __repr__(self) -> str:
        return f"StageOutput({self.path!r})"

    def marker(self) -> dict | None:
        """The completion marker, or ``None`` if the output was never (completely) written."""
        attrs = self.ws.store.group_attrs(self.path, what=self.what)
        if not attrs:
            return None
        m = attrs.get(_MARKER)
        return dict(m) if isinstance(m, dict) else None

    def is_done(self, key: str) -> bool:
        """True iff an ``ok`` marker with exactly this ``key`` exists."""
        m = self.marker()
        return m is not None and m.get("status") == "ok" and m.get("key") == key

    def write(self, arrays: Mapping[str, np.ndarray], attrs: Mapping, *, key: str, seconds: float,
              overwrite: bool = False) -> None:
        """Replace this output: arrays and attrs first, then the ``ok`` marker.

        A content-addressed output already stored ``ok`` under the same key is kept (it is
        equivalent; the first writer wins) unless ``overwrite`` (a forced recompute)."""
        if not isinstance(key, str) or not key:
            raise ValueError(f"{self.what}: key must be a non-empty string, got {key!r}")
        data = to_jsonable(dict(attrs or {}))  # fails before anything is touched
        path = self.ws.store.temp_path() if self.atomic else self.path
        g = self.ws.store.fresh_group(path)  # (in place: the old output and its marker are gone)
        write_arrays(g, dict(arrays or {}), what=self.what)
        # attrs and marker in one metadata document, after the arrays: some outputs carry
        # 60 KB of attrs (a composed scene), which Zarr takes ~25 ms to encode each time
        marker = {"key": key, "status": "ok", "seconds": float(seconds), "message": "",
                  "written_at": now_utc().isoformat()}
        if self.atomic and self.image_id:
            marker["image_id"] = self.image_id
        g.attrs.update({"data": data, _MARKER: marker})
        if self.atomic:  # an ok output of the same key written meanwhile wins: it is equivalent
            self.ws.store.publish(path, self.path, replace=lambda old: overwrite or not _ok(old))

    def write_failure(self, key: str, message: str, *, seconds: float = 0.0) -> None:
        """Replace this output by a ``failed`` marker (no arrays) carrying ``message``
        (a content-addressed ``ok`` output is never replaced by a failure)."""
        path = self.ws.store.temp_path() if self.atomic else self.path
        marker = {"key": str(key), "status": "failed", "seconds": float(seconds), "message": str(message),
                  "written_at": now_utc().isoformat()}
        if self.atomic and self.image_id:
            marker["image_id"] = self.image_id
        self.ws.store.fresh_group(path, attributes={"data": {}, _MARKER: marker})
        if self.atomic:
            self.ws.store.publish(path, self.path, replace=lambda old: not _ok(old))

    def read(self) -> tuple[dict[str, np.ndarray], dict]:
        """``(arrays, attrs)`` of an ``ok`` output.

        Raises
        ------
        EntryNotFound
            No marker, or a ``failed`` one.
        CorruptEntry
            An array cannot be decoded.
        """
        m = self.marker()
        if m is None:
            raise EntryNotFound(f"{self.what}: no completed output")
        if m.get("status") != "ok":
            raise EntryNotFound(f"{self.what}: output failed: {m.get('message', '')}")
        g = self.ws.store.open_group(self.path)
        arrays = {n: read_array(g, n, what=self.what, image_id=self.image_id) for n in array_names(g)}
        return arrays, dict(g.attrs.get("data", {}))

    def attrs(self) -> dict:
        """The attrs of an ``ok`` output, without reading its arrays (``{}`` if none)."""
        a = self.ws.store.group_attrs(self.path, what=self.what) or {}
        m = a.get(_MARKER)
        if not isinstance(m, dict) or m.get("status") != "ok":
            return {}
        return dict(a.get("data", {}))

    def read_array(self, name: str) -> np.ndarray:
        """One array of an ``ok`` output (see :meth:`read` for the errors)."""
        m = self.marker()
        if m is None or m.get("status") != "ok":
            raise EntryNotFound(f"{self.what}: no completed output")
        return read_array(self.ws.store.open_group(self.path), name, what=self.what, image_id=self.image_id)

    def delete(self) -> None:
        self.ws.store.delete(self.path)


def _ok(attrs: dict | None) -> bool:
    """Whether a group's attrs carry an ``ok`` completion marker."""
    m = (attrs or {}).get(_MARKER)
    return isinstance(m, dict) and m.get("status") == "ok"


def _parse_time(v: Any) -> _dt.datetime | None:
    try:
        t = _dt.datetime.fromisoformat(str(v))
    except ValueError:
        return None
    return t.replace(tzinfo=_dt.timezone.utc) if t.tzinfo is None else t


# -- GT SceneModel <-> arrays + attrs -------------------------------------------------
def _scene_to_store(scene: SceneModel) -> tuple[dict[str, np.ndarray], dict]:
    """Meshes as concatenated arrays, everything else (small) as the JSON form."""
    if not isinstance(scene, SceneModel):
        raise ValueError(f"gt must be a SceneModel, got {type(scene).__name__}")
    d = scene.to_dict()
    for o in d["objects"]:
        o.pop("vertices"), o.pop("faces")
    verts = [o.vertices for o in scene.objects]
    faces = [o.faces for o in scene.objects]
    arrays = {
        "object_vertices": np.concatenate(verts) if verts else np.empty((0, 3)),
        "object_faces": np.concatenate(faces).astype(np.int64) if faces else np.empty((0, 3), np.int64),
        "object_nverts": np.array([len(v) for v in verts], np.int64),
        "object_nfaces": np.array([len(f) for f in faces], np.int64),
    }
    return arrays, {"scene": d}


def _scene_from_store(arrays: dict[str, np.ndarray], attrs: dict) -> SceneModel:
    d = attrs["scene"]
    nv, nf = arrays["object_nverts"], arrays["object_nfaces"]
    if len(nv) != len(d["objects"]) or len(nf) != len(d["objects"]):
        raise ValueError(f"{len(d['objects'])} objects but {len(nv)} vertex / {len(nf)} face counts")
    vo = np.concatenate([[0], np.cumsum(nv)])
    fo = np.concatenate([[0], np.cumsum(nf)])
    for i, o in enumerate(d["objects"]):
        o["vertices"] = arrays["object_vertices"][vo[i]:vo[i + 1]]
        o["faces"] = arrays["object_faces"][fo[i]:fo[i + 1]]
    return SceneModel.from_dict(d)
