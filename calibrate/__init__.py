"""segcal calibration: the paper's rigs as batches of worlds (:mod:`calibrate.rigs`),
campaign files, stages, the results ledger, executors and the report.

Depends on :mod:`dem` (the engine) and :mod:`imaging` (the KPIs); neither depends on it.
"""
