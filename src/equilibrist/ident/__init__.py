"""Grey-box identification of the robot from recorded runs."""
