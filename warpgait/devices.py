"""Kinect v2 sensors on USB (pyusb): list them, or say clearly why none can be listed.

A Kinect v2 shows up as Microsoft USB devices 045e:02c4 (Kinect for Windows v2 / Xbox One sensor, the camera)
and 045e:02d8 (its hub/audio interface). warpgait does not record: record with Microsoft's Kinect SDK / Kinect
Studio (or any tool) and export the warpgait Kinect CSV (``warpgait.capture.readers``).
"""

from __future__ import annotations

KINECT_V2_IDS = {(0x045E, 0x02C4): "Kinect v2 sensor (camera)", (0x045E, 0x02D8): "Kinect v2 (hub / audio)"}


class UsbUnavailable(Exception):
    """pyusb or a libusb backend is missing."""


def list_kinects() -> list:
    """[{'vendor': '045e', 'product': '02c4', 'name': ..., 'bus': int, 'address': int}] of connected sensors."""
    try:
        import usb.core
    except ImportError:
        raise UsbUnavailable("pyusb is not installed: pip install pyusb") from None
    try:
        found = list(usb.core.find(find_all=True))
    except usb.core.NoBackendError:
        raise UsbUnavailable("no libusb backend found: install libusb (Debian/Ubuntu: apt-get install libusb-1.0-0; "
                             "macOS: brew install libusb; Windows: pip install libusb-package, or use Zadig "
                             "to bind the Kinect to WinUSB)") from None
    out = []
    for dev in found:
        key = (dev.idVendor, dev.idProduct)
        if key in KINECT_V2_IDS:
            out.append({"vendor": f"{dev.idVendor:04x}", "product": f"{dev.idProduct:04x}",
                        "name": KINECT_V2_IDS[key], "bus": int(dev.bus), "address": int(dev.address)})
    return out
