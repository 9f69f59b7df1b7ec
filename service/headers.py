"""What every answer says about itself to the browser that may be reading it.

:class:`trailerplan.service.middleware.SecurityHeaders` adds these to every
response; the catch-all 500 handler, which Starlette runs outside all
middleware, adds them itself.
"""

from __future__ import annotations

__all__ = ["FALLBACK_CSP", "SECURITY_HEADERS"]

SECURITY_HEADERS: dict[str, str] = {
    # A JSON answer holding a user's "<script>" must never be read as a page or a script.
    "X-Content-Type-Options": "nosniff",
    # Page addresses (?plan=ID) are nobody else's business.
    "Referrer-Policy": "no-referrer",
    # No other site may frame a page of ours and trick clicks out of it.
    "X-Frame-Options": "DENY",
}

# For an HTML answer that brings no policy of its own: it may load and run nothing.
FALLBACK_CSP = "default-src 'none'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
