"""Ground-station MAVLink clients: connections, commands, missions and mission files."""
