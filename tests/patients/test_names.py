"""Names people read are stripped and never blank (issue 23 item 7): a blank patient name is a 422 naming the field."""

from __future__ import annotations

import pytest

from tests.support.api import assert_problem

V = "/api/v1"


def _only_error(body: dict, field: str) -> dict:
    assert [e["loc"][-1] for e in body["errors"]] == [field], body
    return body["errors"][0]


@pytest.mark.parametrize("blank", ["", "   ", "\u00a0\t "])
def test_a_blank_patient_name_is_refused_naming_the_field(client, world, blank):
    a = world["h"]["admin"]
    body = assert_problem(client.post(f"{V}/patients", headers=a, json={"display_name": blank, "room": "7"}), 422)
    error = _only_error(body, "display_name")
    assert error["type"] == "blank"
    assert error["msg"] == "enter the patient's name: it cannot be blank or only spaces"
    assert "display_name" in body["detail"]
    names = [p["display_name"] for p in client.get(f"{V}/patients", headers=a).json()]
    assert all(n.strip() for n in names)


def test_patient_names_and_rooms_are_stripped_and_edits_cannot_blank_them(client, world):
    a = world["h"]["admin"]
    r = client.post(f"{V}/patients", headers=a, json={"display_name": "  Ada Lovelace ", "room": " 7 "})
    assert r.status_code == 201, r.text
    p = r.json()
    assert (p["display_name"], p["room"]) == ("Ada Lovelace", "7")
    body = assert_problem(client.patch(f"{V}/patients/{p['id']}", headers=a, json={"display_name": "  "}), 422)
    assert _only_error(body, "display_name")["type"] == "blank"
    body = assert_problem(client.patch(f"{V}/patients/{p['id']}", headers=a, json={"display_name": "Ada\nX"}), 422)
    assert "line breaks" in _only_error(body, "display_name")["msg"]
    assert client.get(f"{V}/patients/{p['id']}", headers=a).json()["display_name"] == "Ada Lovelace"
    r = client.patch(f"{V}/patients/{p['id']}", headers=a, json={"room": "   ", "timezone": " Europe/Berlin "})
    assert (r.json()["room"], r.json()["timezone"]) == ("", "Europe/Berlin")
    body = assert_problem(client.patch(f"{V}/patients/{p['id']}", headers=a, json={"timezone": "Berlin"}), 422)
    assert (
        _only_error(body, "timezone")["msg"]
        == "'Berlin' is not a time zone: choose one from the list, e.g. Europe/Berlin"
    )


def test_user_display_names_and_relations_are_stripped(client, world):
    a = world["h"]["admin"]
    new = {"username": "kim", "password": "long enough pw", "role": "nurse", "display_name": "  Kim Night  "}
    r = client.post(f"{V}/users", headers=a, json=new)
    assert r.status_code == 201, r.text
    assert r.json()["display_name"] == "Kim Night"
    r = client.patch(f"{V}/users/{r.json()['id']}", headers=a, json={"display_name": "   "})
    assert r.json()["display_name"] == ""  # optional: white space alone is no name, and lists show the user name
    body = assert_problem(
        client.post(f"{V}/users", headers=a, json={**new, "username": "lee", "display_name": "a\tb"}), 422
    )
    assert _only_error(body, "display_name")["type"] == "control_character"
    rel1 = world["users"]["rel1"]
    r = client.put(f"{V}/patients/{world['p2']}/relatives/{rel1}", headers=a, json={"relation": " niece "})
    assert r.json()["relation"] == "niece"
