"""The study as an application: its Python API (:mod:`.api`, re-exported by :mod:`softarm`) and the
``softarm`` command over it (:mod:`.cli`, with the sweep's sub-command in :mod:`.sweep_cli`).

They sit above the study, its sweeps and its component tests, which never import them.
"""
