"""Vehicle-side MAVLink micro-protocols as sans-I/O state machines.

Each protocol object takes pymavlink messages and a time ``now`` (seconds, any
monotonic origin) and produces messages and events; it never touches sockets,
asyncio or clocks, so the asyncio shell that moves bytes can be written (and
these tested) separately. Common surface (see ``wire.Endpoint``):

    receive(msg, now)          feed one decoded message
    messages_to_send(now)      drain the messages to put on the link
    get_timer() / handle_timer(now)   next deadline, and run it when due
    next_event()               (params, mission) drain events for the autopilot

Modules: ``params`` (parameter table + PARAM_* protocol), ``mission``
(MISSION_* protocol), ``command`` (COMMAND_LONG/INT dispatcher), ``wire``
(addressing and text-field helpers shared by the three).
"""
