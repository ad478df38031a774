"""Table 2: TD3 trained with each pipeline (replay, rule, open-loop, closed-loop adversaries), evaluated in log
replay and safety-critical traffic (`python -m catbench bench training`).

- `config`: the presets (`PROTOCOLS`: training budget and evaluation schedule) and `SweepConfig`;
- `sweep`: training and evaluating every (pipeline, seed) run, resumable, on processes or Ray;
- `report`: `summary.json`, `table.md`, `curves.png` from the finished runs;
- `analysis`: the per-(seed, scene) values, the pre-registered paired contrasts and the attack accounting.
"""
