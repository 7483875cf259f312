"""The technician's screen: a live alignment view in the browser, and the browser as the operator.

Modules (one concept each): ``view`` (live readings and events → the
page's JSON: gauges against the spec, wheel health, the top view), ``feed``
(the master's events and readings fanned out to the pages without ever
making a master thread wait), ``operator`` (``WebOperator``: Done/Cancel on
the page through the ``Operator`` interface), ``app`` (the Starlette
application: page, Server-Sent Events, API, token-guarded control), ``server``
(uvicorn on a thread of its own). The page itself is ``static/``.

Usage::

    from toecan.web import LiveFeed, WebOperator, WebServer
    feed = LiveFeed(spec).attach(master)
    operator = WebOperator(feed)                 # hands=SimOperator(master) on simulated sensors
    master.operator = operator
    with WebServer(feed, "8080", operator=operator, abort=master.abort) as web:
        print(web.control_url)                   # the token is in its fragment
        master.start()
        operator.wait_start()                    # the page's Start button
        feed.set_report(AlignmentReport(master.run_procedure().result, spec))

Needs the ``web`` extra (Starlette, uvicorn): ``pip install 'toecan[web]'``.
"""

from .feed import LiveFeed
from .operator import WebOperator
from .server import WebError, WebServer, parse_listen
from .view import Units, reading_view

__all__ = ["LiveFeed", "WebOperator", "WebServer", "WebError", "parse_listen", "Units", "reading_view"]
