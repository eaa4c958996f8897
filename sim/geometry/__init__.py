"""Where things are: drawn and generated metric layouts of a topology, and node placement. Never imports mujoco."""
