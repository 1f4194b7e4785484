"""Closed-loop runners that fly the autopilot's core against the plant without MAVLink:
offline single flights, the compiled batch, step responses. The only place in
sim_bridge that imports the autopilot's logic."""
