"""Crazyflie 2.x through cflib: ``radio://`` ``usb://`` ``udp://`` (docs/crazyflie.md).

``link`` the adapter (``CrazyflieLink``); ``uri`` URI parsing; ``session`` one vehicle's cflib
session; ``worker`` the command thread; ``state`` the logged state block; ``radio`` the packet
budget of one Crazyradio shared by its vehicles.

cflib runs its own threads: its callbacks reach the event loop through
``call_soon_threadsafe``, and every cflib call runs on a command thread
(``worker.CommandWorker``), so nothing in the adapter blocks the event loop. The Crazyflie unit
conversions (degrees and millimetres on the wire, battery from ``pm.*``) are in ``state``; the
Crazyflie's world frame is taken as the GCS frame.
"""

from gcs.links.crazyflie.link import CrazyflieLink

__all__ = ["CrazyflieLink"]
