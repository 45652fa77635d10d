"""Serve the deployments of ``deploy/prefect.yaml`` from this process (no work pool needed).

    python deploy/serve.py                      # every deployment, schedules on
    python deploy/serve.py --only nightly       # one of them
    python deploy/serve.py --no-schedules       # triggered runs only (prefect deployment run ...)

Reads the YAML (anchors and ``<<`` merges resolved by the YAML loader), imports
each entrypoint relative to the checkout and calls ``prefect.serve``. Talks to
``PREFECT_API_URL`` (a real server), else starts one local API server for the
run and prints its URL.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def load_deployments(path: Path = HERE / "prefect.yaml", only: list[str] | None = None,
                     schedules: bool = True) -> list:
    """``RunnerDeployment`` objects of the deployments in ``path`` (optionally only some names)."""
    import yaml
    from prefect.utilities.importtools import import_object

    spec = yaml.safe_load(path.read_text())
    out = []
    names = [d["name"] for d in spec.get("deployments", [])]
    unknown = sorted(set(only or []) - set(names))
    if unknown:
        raise ValueError(f"{path}: no deployment(s) {unknown} (has {names})")
    for d in spec.get("deployments", []):
        if only and d["name"] not in only:
            continue
        flow = import_object(str(ROOT / d["entrypoint"].split(":")[0]) + ":" + d["entrypoint"].split(":")[1])
        params = {k: v for k, v in (d.get("parameters") or {}).items()}
        kw = {}
        if schedules and d.get("schedules"):
            from prefect.schedules import Cron

            kw = {"schedules": [Cron(s["cron"], timezone=s.get("timezone")) for s in d["schedules"] if "cron" in s]}
        out.append(flow.to_deployment(name=d["name"], parameters=params, tags=d.get("tags"),
                                      description=d.get("description"), **kw))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", action="append", help="serve only this deployment (repeatable)")
    ap.add_argument("--no-schedules", action="store_true", help="serve without the cron schedules")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    os.chdir(ROOT)
    from prefect import serve

    from flows.runtime import ensure_prefect_api

    print(f"Prefect API: {ensure_prefect_api()}", flush=True)
    serve(*load_deployments(only=args.only, schedules=not args.no_schedules))


if __name__ == "__main__":
    main()
