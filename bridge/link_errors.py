"""The error of the companion's MAVLink link: what the link and what it drives raise.

Apart from ``bridge.vehicle_link`` so that the modules the link itself uses (the events'
MAVLink FTP download, ``bridge.px4_events``) raise and catch it without importing the link.
"""


class LinkError(Exception):
    """The link cannot do what was asked (no vehicle, a command timed out, ...)."""
