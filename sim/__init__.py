"""The simulation side, one room per concern: scenarios, geometry, physics (MuJoCo), worlds, evaluation."""
