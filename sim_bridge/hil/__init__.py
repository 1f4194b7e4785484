"""The plant's MAVLink side: the HIL server, fault commands and the `aftc-sim` process shell."""
