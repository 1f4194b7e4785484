"""Default UDP ports, in the style of PX4 SITL; instance N adds N to each but the GCS port.

The autopilot binds LOCAL_GCS_PORT + N and sends to GCS_PORT (one ground station sees
every instance, by system id); it binds LOCAL_API_PORT + N and sends to API_PORT + N;
it binds HIL_PORT + N for the plant, which sends from any port and is answered there.
"""
GCS_PORT = 14550
API_PORT = 14540
LOCAL_GCS_PORT = 18570
LOCAL_API_PORT = 14580
HIL_PORT = 4560
LOOPBACK = "127.0.0.1"
MAX_INSTANCE = 99


def sysid_of(instance: int) -> int:
    return 1 + instance
