"""The MuJoCo robot and its world: scenes, the drive, sensing, the EKF, battery and energy model, calibration. The only room that imports mujoco or filterpy."""
