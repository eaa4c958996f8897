"""Evaluation: run specs, sweeps and their backends, manifests, banks, the contract audit, counterfactual replays, online learning, guard and graph-world calibration."""
