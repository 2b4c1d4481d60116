"""The small pages behind the links of an e-mail: confirm the address, stop the e-mails.

Opening a link changes nothing (mail scanners open every link of a message): the page names the address
and the patient and has one button, which posts back to the same link.  A mail program's own
unsubscribe button posts to the link directly (RFC 8058 one-click).  Plain HTML with one inline style
(the site's policy allows inline styles, no scripts), escaped throughout.
"""

from __future__ import annotations

from html import escape

from carewatch.webhooks.enums import LinkOutcome, TokenPurpose
from carewatch.webhooks.service import LinkResult

STYLE = (
    "body{font:1.05rem/1.5 system-ui,sans-serif;max-width:34rem;margin:2rem auto;padding:0 1rem;color:#1b1f24}"
    "h1{font-size:1.4rem}button{font:inherit;padding:.6rem 1.2rem;border-radius:6px;border:0;"
    "background:#0b57d0;color:#fff;cursor:pointer}.muted{color:#555}"
)


def _page(title: str, *paragraphs: str, form: str = "") -> str:
    body = "".join(f"<p>{p}</p>" for p in paragraphs)
    return (
        f'<!doctype html><html lang="en"><head><meta charset="utf-8">'
        f'<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{escape(title)} – CareWatch</title><style>{STYLE}</style></head>"
        f"<body><main><h1>{escape(title)}</h1>{body}{form}</main></body></html>"
    )


def _about(result: LinkResult) -> str:
    return f"the alerts about {escape(result.patient_name or 'a resident')} to <strong>{escape(result.address or '')}</strong>"


INVALID = (
    "This link does not work",
    "It may have been copied incompletely, or a newer e-mail replaced it, or the subscription was deleted.",
    '<span class="muted">Nothing was changed. Ask the care home, or whoever set up the e-mails, for a new one.</span>',
)


def confirm_page(result: LinkResult, *, action: str, done: bool) -> str:
    """The confirmation page: before (a button) or after pressing it."""
    match result.outcome:
        case LinkOutcome.INVALID:
            return _page(*INVALID)
        case LinkOutcome.EXPIRED:
            return _page(
                "This link has expired",
                f"It was for {_about(result)}. Nothing was changed.",
                "Ask for a new confirmation e-mail on the Notifications page of CareWatch (or ask the care home).",
            )
        case LinkOutcome.ALREADY:
            return _page("Already confirmed", f"CareWatch sends {_about(result)}. Nothing more to do.")
    if done:
        return _page("Address confirmed", f"CareWatch will send {_about(result)}.", "You can close this page.")
    return _page(
        "Confirm your e-mail address",
        f"CareWatch was asked to send {_about(result)}.",
        form=f'<form method="post" action="{escape(action)}"><button type="submit">Yes, send them to me</button></form>'
        '<p class="muted">If you did not ask for this, close this page: nothing will be sent.</p>',
    )


def unsubscribe_page(result: LinkResult, *, action: str, done: bool) -> str:
    """The unsubscribe page: before (a button) or after pressing it."""
    match result.outcome:
        case LinkOutcome.INVALID | LinkOutcome.EXPIRED:
            return _page(*INVALID)
        case LinkOutcome.ALREADY:
            return _page("Already stopped", f"CareWatch no longer sends {_about(result)}.")
    if done:
        return _page(
            "E-mails stopped",
            f"CareWatch no longer sends {_about(result)}.",
            "The care home sees that you stopped them. To have them again, it (or you, on the Notifications page)"
            " re-enables the subscription, and you confirm the address once more.",
        )
    return _page(
        "Stop these e-mails?",
        f"This stops {_about(result)}.",
        form=f'<form method="post" action="{escape(action)}"><button type="submit">Stop the e-mails</button></form>',
    )


def link_page(purpose: TokenPurpose, result: LinkResult, *, action: str, done: bool) -> str:
    page = confirm_page if purpose == TokenPurpose.CONFIRM else unsubscribe_page
    return page(result, action=action, done=done)


def status_of(result: LinkResult) -> int:
    return {LinkOutcome.INVALID: 404, LinkOutcome.EXPIRED: 410}.get(result.outcome, 200)
