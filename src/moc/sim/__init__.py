"""MuJoCo simulation of the workcell: Baxter arm, gripper, wrist sensors, table, objects."""
