"""The live viewer (``cervixmj view``, docs/viewer.md): an induction simulated as it plays,
in the browser through MuJoCo Studio's WebViewer, or in its desktop window.

``playback`` holds what is played (no Studio import), ``plugins`` the Studio plugins,
``launch`` the host and port checks and the start.
"""
