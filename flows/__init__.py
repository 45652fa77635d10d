"""Prefect flows of scene3d and the ``scene3d`` command line.

Prefect runs quiet and offline unless told otherwise: these
defaults are set before any flow starts Prefect's ephemeral API server.
"""

import os as _os

for _k, _v in (("DO_NOT_TRACK", "1"), ("PREFECT_SERVER_ANALYTICS_ENABLED", "false"),
               ("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")):
    _os.environ.setdefault(_k, _v)
