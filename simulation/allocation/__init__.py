"""Allocation experiments: make-or-buy vs random vs centralised OR-Tools (thesis 4.5.2, 4.5.3).

Modules: `scenarios` (hexagon sets, task files, fleets), `approaches` (MB through the
make-or-buy engine, Random, OR-Tools with Euclidean or market cost), `experiment_mapping`
(4.5.2), `experiment_heterogeneous` (4.5.3, Table 4.8), `metrics` (bootstrap CIs, deviation
from MB), `optimality` and `scaling` (beyond the thesis), `plots`.
"""
