"""Reading the vehicle's event definitions over MAVLink FTP never takes the flight down.

pymavlink's ``mavftp`` gives a transfer up by calling its callback with None instead of
a file (its session ends on a timeout: seen on PX4 SITL at 5x on a loaded machine), and
the bridge read ``None.read()``: an AttributeError, a traceback and exit 1 before arming.
The definitions are a nicety (the names of PX4's reasons); without them the flight goes
on, saying why there are none.
"""

from __future__ import annotations

import pytest
from pymavlink import mavftp

from bridge.px4_events import _download
from bridge.vehicle_link import VehicleLink
from tools.lockstep import LockstepTransport, LockstepVehicle


@pytest.fixture
def link():
    vehicle = LockstepVehicle()
    link = VehicleLink("lockstep", transport=LockstepTransport(vehicle))
    link.wait_heartbeat(5.0)
    yield link
    link.close()


def test_a_transfer_mavftp_gives_up_is_a_file_not_read(link, monkeypatch):
    given_up = []

    def give_up(self, op_name, timeout=5):   # what mavftp's __terminate_session does
        if self.callback is not None:     # (MAVFTP's constructor waits for a reply too)
            self.callback(None)
            self.callback = None
            given_up.append(op_name)
        return mavftp.MAVFTPReturn(op_name, mavftp.FtpError.RemoteReplyTimeout)

    monkeypatch.setattr(mavftp.MAVFTP, "process_ftp_reply", give_up)
    with pytest.raises(OSError, match="could not read /etc/extras/all_events.json.xz"):
        _download(link, "/etc/extras/all_events.json.xz")
    assert given_up == ["OpenFileRO"]


def test_an_error_inside_mavftp_is_an_oserror_naming_it(link, monkeypatch):
    def broken(self, op_name, timeout=5):
        if self.callback is None:
            return mavftp.MAVFTPReturn(op_name, mavftp.FtpError.Success)
        raise AttributeError("'NoneType' object has no attribute 'read'")

    monkeypatch.setattr(mavftp.MAVFTP, "process_ftp_reply", broken)
    with pytest.raises(OSError, match="MAVLink FTP failed reading /x.json .AttributeError"):
        _download(link, "/x.json")
    assert link.ftp_inbox is None   # the link's replies go back to the link
