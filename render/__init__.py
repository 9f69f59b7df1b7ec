"""Pictures and pages: plan and map PNGs, map images, the offline HTML report, and the viewer's assets.

Every heavy library (matplotlib, PIL) is imported inside the function that
draws, so importing this package costs nothing.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["STATIC"]

# The viewer's page, scripts and vendored Leaflet: served by the service, inlined by the report.
STATIC = Path(__file__).resolve().parent / "static"
