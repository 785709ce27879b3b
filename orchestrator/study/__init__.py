"""The paper's study on top of the co-simulation engine (:mod:`orchestrator`).

The engine (``orchestrator/*.py``: system description, wiring, slaves, master, results, SSP, units,
output folder, the runner of a study's runs) knows nothing of arms; this package knows the roles ``plant``
and ``controller`` of the FMU contract and everything built on them: the shipped scenarios (:mod:`.runs`), the
no-FMI loop (:mod:`.direct`), the acceptance checks AC1-AC10 (:mod:`.acceptance`) and the metrics
(:mod:`.metrics`) that ``softarm verify`` and sweeps share, the figures (:mod:`.figures`), the S12
contract (:mod:`.contract`), sweeps (:mod:`.sweep`) and the ``softarm`` command (:mod:`.cli`).
It imports the engine; the engine never imports it (``tests/orchestrator/test_layering.py``).
"""
