"""Names and short labels people read: a patient's name, a user's display name, a board's serial number, a room.

Every such API field is a ``str`` with one of the validators below: white space at either end is
stripped (``"  Ada "`` is stored as ``"Ada"``), control characters (line
breaks, tabs, NUL) are refused, and a name that must be given
(:func:`required`) is refused when nothing but white space is left, so
that a tile never shows a blank where a resident's name belongs.  A field
that may be empty (:func:`optional`) stores white space alone as ``""``.
Refusals are pydantic errors with a sentence a person reads, which the API
returns as a 422 problem naming the field::

    PatientName = Annotated[str, Field(max_length=200), names.required("the patient's name")]
"""

from __future__ import annotations

import unicodedata

from pydantic import AfterValidator
from pydantic_core import PydanticCustomError


def _describe(ch: str) -> str:
    name = unicodedata.name(ch, "")
    return f"U+{ord(ch):04X}" + (f" {name}" if name else "")


def _clean(value: str, what: str) -> str:
    text = value.strip()
    bad = next((ch for ch in text if unicodedata.category(ch) == "Cc"), None)
    if bad is not None:
        raise PydanticCustomError(
            "control_character",
            "{what} cannot contain line breaks, tabs or other control characters ({character})",
            {"what": what, "character": _describe(bad)},
        )
    return text


def required(what: str) -> AfterValidator:
    """The validator of a name that must hold more than white space (``what``: "the patient's name")."""

    def check(value: str) -> str:
        text = _clean(value, what)
        if not text:
            raise PydanticCustomError("blank", "enter {what}: it cannot be blank or only spaces", {"what": what})
        return text

    return AfterValidator(check)


def optional(what: str) -> AfterValidator:
    """The validator of a text that may be empty: white space alone becomes ``""``."""
    return AfterValidator(lambda value: _clean(value, what))
