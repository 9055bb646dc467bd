"""The operator's screen: the data processing centre of the paper's Fig. 1 as something to look at.

``follow --web HOST:PORT`` serves a live page of the airspace from the running service (docs/screen.md):

* :mod:`.snapshot` -- what the page shows, copied from the service in its own thread; readsb's
  ``aircraft.json`` and ``receiver.json``;
* :mod:`.server`   -- the asyncio HTTP server: the page, one Server-Sent Event a second, acknowledgements;
* ``static/``      -- the page itself (HTML, a canvas drawn by plain JavaScript, CSS): no CDN, no library.
"""
from .server import Screen, ScreenConfig

__all__ = ["Screen", "ScreenConfig"]
