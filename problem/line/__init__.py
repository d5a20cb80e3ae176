"""A line of consecutive tensioning sections, each identified on its own, the results tiled.

- :mod:`problem.line.manifest`: the TOML manifest (``[line]``, ``[[section]]``) and a section's
  config;
- :mod:`problem.line.inputs`: what a section's result depends on (the inputs hash) and which
  sections a rerun skips;
- :mod:`problem.line.tiling`: where the sections lie along the line, which spans stay
  unidentified and why;
- :mod:`problem.line.dataset`: the per-section results joined into one line dataset;
- :mod:`problem.line.run`: :func:`~problem.line.run.run_line`, the orchestration without
  Prefect (``catenary line``; the ``identify-line`` flow runs it with a Prefect section runner).
"""
