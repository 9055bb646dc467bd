"""The operator's screen: the data processing centre of the paper's Fig. 1 as something to look at.

``follow --web HOST:PORT`` serves a live page of the airspace from the running service (docs/screen.md):

* :mod:`.snapshot` -- what the page shows, copied from the service in its own thread; readsb's
  ``aircraft.json`` and ``receiver.json``;
* :mod:`.server`   -- the service's side: when to take a snapshot, the page server started and fed, acknowledgements
  written;
* :mod:`.page_server` -- the asyncio HTTP server, a process of its own: the page, one Server-Sent Event a second;
  :mod:`.frames`, the pipe between them;
* ``static/``      -- the page itself (HTML, a canvas drawn by plain JavaScript, CSS): no CDN, no library.
"""
from .server import Screen, ScreenConfig

__all__ = ["Screen", "ScreenConfig"]
