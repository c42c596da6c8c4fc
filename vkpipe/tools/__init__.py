"""Tools beside the renderer, behind the ``tools`` extra (matplotlib, flip-evaluator).

- ``vkpipe.tools.accuracy``: speed against accuracy, the sweep behind
  ``vkpipe bench SCENE...`` (docs/accuracy.md); it measures with
  ``accuracy_sweep`` and ``silhouette`` and reports with ``accuracy_report``.
- ``vkpipe.tools.studies``: the stability studies behind ``vkpipe study NAME``
  (docs/stability.md), one module per group: ``study_depth``,
  ``study_shading``, ``study_geometry``, on ``study_common``.
- ``vkpipe.tools.tables``: the one CSV writer of both.

Nothing in a render imports this package: the CLI imports it inside the
``bench`` and ``study`` commands only, and the package itself imports no
optional dependency until a chart is drawn.
"""
