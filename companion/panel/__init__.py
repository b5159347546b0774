"""The pilot panel: a FastAPI app over :class:`companion.service.CompanionService`.

``create_app(service, settings)`` builds it; :func:`companion.panel.server.serve` runs it
with uvicorn inside the caller's event loop. Every ``/api`` route and the ``/ws/state``
WebSocket need a session (``POST /api/login`` with the pilot token); the static page in
``web/`` is public (it holds no data).
"""

from companion.panel.app import create_app
from companion.panel.settings import PanelSettings

__all__ = ["PanelSettings", "create_app"]
