"""The service layer of scene3d: plain functions that the Prefect flows (``flows/*.py``)
and the ``scene3d`` commands (``flows/commands/``) both call.

    scenelib  ←  storage  ←  tasks  ←  service  ←  flows

Nothing here imports Prefect, Typer or :mod:`flows`: training a workspace
(:mod:`service.train`), the report (:mod:`service.report`), SynthRooms generation
(:mod:`service.synth`), planning and the in-process evaluation of a run
(:mod:`service.runs`, with the run records of :mod:`service.records`), reading a
user's frame and parsing it (:mod:`service.frames`), and the one error type for a
user's mistake (:mod:`service.errors`).
"""
