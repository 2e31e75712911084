"""Pneumatic flap-wheel polishing-force plant (ROS-free physics core, simulator, DAQ bridge)."""
