"""What kind of network interface the kernel says a name is (rtnetlink, no ``ip`` needed).

``socketcan`` arming goes by the kernel's own word: ``IFLA_INFO_KIND`` of the link is
``vcan`` for a virtual CAN interface and ``can`` for a CAN controller driver (USB, PCI,
SPI adapters); a ``vcan5`` can just as well be a renamed ``can0``, a ``vxcan`` tunnel or
anything else. Read with one ``RTM_GETLINK`` request on an ``AF_NETLINK`` socket.
"""

from __future__ import annotations

import socket
import struct
from pathlib import Path

NETLINK_ROUTE = 0
RTM_GETLINK = 18
RTM_NEWLINK = 16
NLMSG_ERROR = 2
NLM_F_REQUEST = 1
IFLA_LINKINFO = 18
IFLA_INFO_KIND = 1
ARPHRD_CAN = 280

_NLMSGHDR = struct.Struct("=IHHII")
_IFINFOMSG = struct.Struct("=BxHiII")
_RTATTR = struct.Struct("=HH")


def _attrs(data: bytes, start: int, end: int) -> dict[int, bytes]:
    out: dict[int, bytes] = {}
    pos = start
    while pos + _RTATTR.size <= end:
        length, kind = _RTATTR.unpack_from(data, pos)
        if length < _RTATTR.size:
            break
        out[kind & 0x3FFF] = data[pos + _RTATTR.size: pos + length]
        pos += (length + 3) & ~3
    return out


def link_kind(ifname: str) -> str | None:
    """The kernel's kind of interface ``ifname``: ``"vcan"``, ``"can"``, ``"veth"``, ... or
    ``""`` for a device without a link kind (e.g. ``lo``); ``None`` when it does not exist.

    Examples
    --------
    >>> link_kind("lo"), link_kind("no-such-if0")
    ('', None)
    """
    try:
        index = socket.if_nametoindex(ifname)
    except OSError:
        return None
    body = _IFINFOMSG.pack(socket.AF_UNSPEC, 0, index, 0, 0)
    header = _NLMSGHDR.pack(_NLMSGHDR.size + len(body), RTM_GETLINK, NLM_F_REQUEST, 1, 0)
    with socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, NETLINK_ROUTE) as sock:
        sock.settimeout(2.0)
        sock.send(header + body)
        data = sock.recv(65536)
    length, kind, _flags, _seq, _pid = _NLMSGHDR.unpack_from(data, 0)
    if kind == NLMSG_ERROR or kind != RTM_NEWLINK:
        return None
    attrs = _attrs(data, _NLMSGHDR.size + _IFINFOMSG.size, min(length, len(data)))
    info = attrs.get(IFLA_LINKINFO)
    if info is None:
        return ""
    nested = _attrs(info, 0, len(info))
    return nested.get(IFLA_INFO_KIND, b"").rstrip(b"\0").decode("ascii", "replace")


def link_type(ifname: str) -> int | None:
    """ARPHRD type from sysfs (280 = CAN), None when unknown."""
    try:
        return int(Path("/sys/class/net", ifname, "type").read_text().strip())
    except (OSError, ValueError):
        return None
