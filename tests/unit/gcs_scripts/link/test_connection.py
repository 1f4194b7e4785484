"""connect_to_vehicle, the one connect-and-wait of `aftc fly`, `aftc fault` and `aftc mission`."""
import pytest

from firmware_py.errors import UserError
from gcs_scripts.link import connection


class _Conn:
    closed = False

    def close(self):
        self.closed = True


@pytest.fixture
def conn(monkeypatch):
    c = _Conn()
    monkeypatch.setattr(connection, "connect", lambda address, key=None: c)
    return c


def test_what_heard_keeps_is_returned(conn):
    seen = []
    kept = connection.connect_to_vehicle("udpin:1.2.3.4:5", None, 3, 2.5,
                                         heard=lambda c, sysid, wait_s: seen.append((c, sysid, wait_s)) or "link")
    assert kept == "link" and seen == [(conn, 3, 2.5)] and not conn.closed


def test_no_heartbeat_closes_and_says_where_and_how_long(conn):
    with pytest.raises(UserError, match=r"^no vehicle \(sysid 3\) heard on udpin:1\.2\.3\.4:5 within 2\.5 s$"):
        connection.connect_to_vehicle("udpin:1.2.3.4:5", None, 3, 2.5, heard=lambda c, s, w: None)
    assert conn.closed


def test_the_default_wait_is_for_a_heartbeat(conn, monkeypatch):
    monkeypatch.setattr(connection, "wait_heartbeat", lambda c, sysid, timeout: "HEARTBEAT" if sysid == 1 else None)
    assert connection.connect_to_vehicle("udpin:x:1", None, 1, 1.0) is conn
    with pytest.raises(UserError, match="no vehicle"):
        connection.connect_to_vehicle("udpin:x:1", None, 2, 1.0)


def test_an_address_that_cannot_be_opened(monkeypatch):
    def refuse(address, key=None):
        raise OSError("Address already in use")
    monkeypatch.setattr(connection, "connect", refuse)
    with pytest.raises(UserError, match=r"^cannot open udpin:1\.2\.3\.4:5: Address already in use$"):
        connection.connect_to_vehicle("udpin:1.2.3.4:5", None, 1, 1.0)
