"""Real captures: calibration of the thermal/visible rig, turntable poses from ArUco
markers, and ingestion of raw frames into a ``tpmvs-scene/1`` folder.

Modules: ``layout`` (the capture folder), ``boards`` and ``calibration`` (Zhang,
stereo), ``rig`` (``calibration.json``), ``turntable`` (ArUco, one-axis pose
refinement), ``preprocess`` and ``ingest`` (frames -> scene), ``sheet`` (AoLP
contact sheet), ``synthetic`` and ``synth_render`` (captures with ground truth).
See ``docs/capture.md``.
"""
