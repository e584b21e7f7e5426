"""Tasks the robot performs with its models: servoing, picking, placing, table setting."""
