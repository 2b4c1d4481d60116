"""What a username and a password must be (OWASP ASVS 2.1, issue 12 item 12).

Usernames: NFKC-normalised (so a full-width ``ＡＤＭＩＮ`` is ``ADMIN``), 1–64
characters of ``A–Z a–z 0–9 . _ @ -``, no control or format characters;
they are compared case-insensitively: the store keys every account by the
folded name (:func:`carewatch.accounts.models.fold_username`), so ``ADMIN``
cannot be created beside ``admin`` and logs in as ``admin``.

Passwords: any printable Unicode (spaces and emoji included), at least
``min_password_length`` characters once runs of white space count as one, at
most :data:`MAX_PASSWORD_LENGTH`, no control characters (C0, C1, DEL, NUL),
no lone surrogates, no invisible format characters (bidi controls, BOM, soft
hyphen; the emoji joiners ZWJ/ZWNJ are allowed), and a zxcvbn strength score
of at least ``min_password_score`` — zxcvbn knows the common and breached
passwords of its shipped lists, keyboard walks, repeats, dates and l33t,
and is given the username, the display name and the service's name, so a
password built from them is weak.  The problems are told in words a person
understands (zxcvbn's warning and suggestions).
"""

from __future__ import annotations

import re
import threading
import unicodedata

from zxcvbn import zxcvbn

USERNAME_MAX_LENGTH = 64
MAX_PASSWORD_LENGTH = 128  # ASVS 2.1.2: at least 64 allowed, more than 128 denied
USERNAME_CHARACTERS = re.compile(r"[A-Za-z0-9_.@-]+")
SITE_WORDS = ("carewatch", "care watch", "dementia")
_ALLOWED_FORMAT = {"\u200c", "\u200d"}  # ZWNJ, ZWJ: parts of emoji sequences and of some scripts
_zxcvbn_lock = threading.Lock()  # zxcvbn keeps the user inputs in a module-level dictionary


def normalize_username(raw: str) -> str:
    return unicodedata.normalize("NFKC", raw)


def _describe(ch: str) -> str:
    name = unicodedata.name(ch, "")
    return f"U+{ord(ch):04X}" + (f" {name}" if name else "")


def username_problem(name: str) -> str | None:
    """Why ``name`` (already NFKC-normalised) is not a valid username, or None."""
    if not name:
        return "a username is needed"
    bad = next((ch for ch in name if unicodedata.category(ch).startswith("C")), None)
    if bad is not None:
        return f"control or invisible characters are not allowed in a username ({_describe(bad)})"
    if len(name) > USERNAME_MAX_LENGTH:
        return f"at most {USERNAME_MAX_LENGTH} characters"
    if not USERNAME_CHARACTERS.fullmatch(name):
        return "only letters A–Z, digits and . _ @ - are allowed in a username (no spaces)"
    return None


def check_username(raw: str) -> str:
    """The normalised username; ``ValueError`` with the reason when it is not valid."""
    name = normalize_username(raw)
    problem = username_problem(name)
    if problem:
        raise ValueError(problem)
    return name


def _forbidden_character(password: str) -> str | None:
    for ch in password:
        cat = unicodedata.category(ch)
        if cat in ("Cc", "Cs") or (cat == "Cf" and ch not in _ALLOWED_FORMAT):
            return ch
    return None


def password_problem(
    password: str, *, min_length: int, min_score: int, user_inputs: tuple[str, ...] = ()
) -> str | None:
    """Why ``password`` may not be set, in words for the person choosing it; None when it is fine."""
    bad = _forbidden_character(password)
    if bad is not None:
        return (
            f"control or invisible characters are not allowed in a password ({_describe(bad)}); "
            "letters, digits, spaces, punctuation and emoji are"
        )
    effective = re.sub(r"\s+", " ", password)
    if len(effective) < min_length:
        return (
            f"at least {min_length} characters (runs of spaces count as one); "
            "a passphrase of a few uncommon words is easy to remember and hard to guess"
        )
    if len(password) > MAX_PASSWORD_LENGTH:
        return f"at most {MAX_PASSWORD_LENGTH} characters"
    inputs = [w for w in dict.fromkeys(_words(user_inputs) + list(SITE_WORDS)) if w]
    with _zxcvbn_lock:
        result = zxcvbn(password, user_inputs=inputs, max_length=MAX_PASSWORD_LENGTH)
    if result["score"] >= min_score:
        return None
    feedback = result.get("feedback") or {}
    parts = [feedback.get("warning") or "", *list(feedback.get("suggestions") or [])]
    advice = " ".join(p.strip() for p in parts if p and p.strip())
    return f"too easy to guess (strength {result['score']} of 4, at least {min_score} needed). " + (
        advice or "Use a longer passphrase of uncommon words."
    )


def _words(inputs: tuple[str, ...]) -> list[str]:
    """Each input whole and split into its words (``ada.lovelace`` → ``ada``, ``lovelace``)."""
    out: list[str] = []
    for text in inputs:
        if not text:
            continue
        out.append(text)
        out += [w for w in re.split(r"[\W_]+", text) if len(w) >= 3]
    return out
