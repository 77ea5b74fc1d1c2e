"""One palette for every picture: the Rerun dashboard, the plots (summary.png, validate's) and
the video draw each vehicle and each network in the same colour."""

from __future__ import annotations

import functools

#: Vehicle colours: matplotlib's tab10 without its blue, which the video's water shares.
VEHICLE_PALETTE = (1, 2, 3, 4, 5, 6, 8, 9, 7)
#: The networks' colours, RGB 0-255 (dark enough for white plots and the viewer's light theme).
NETWORK_COLOURS = {"auv": (31, 95, 191), "asv": (224, 138, 0), "cmfc": (110, 110, 110)}


@functools.cache
def vehicle_colour(j: int) -> tuple[int, int, int]:
    """Vehicle j's colour, RGB 0-255 (tab10 read once per vehicle)."""
    import matplotlib

    c = matplotlib.colormaps["tab10"](VEHICLE_PALETTE[j % len(VEHICLE_PALETTE)])
    return tuple(int(round(255 * v)) for v in c[:3])


def unit_rgb(rgb: tuple[int, ...]) -> tuple[float, ...]:
    """An RGB 0-255 colour as matplotlib's 0-1."""
    return tuple(c / 255.0 for c in rgb)
