"""Launching SITL: the autopilot and plant processes and a scripted run over MAVLink."""
