"""Zenoh key expressions: built from names, parsed back, bad keys and names refused."""

from __future__ import annotations

import pytest

from edgeis.protocol import (
    LIVELINESS_PATTERN,
    METHOD_INFER,
    SERVICE_SEGMENTATION,
    STATS_PATTERN,
    InvalidKey,
    ProtocolError,
    StatusCode,
    parse_query_key,
    server_id_from_liveliness_key,
    server_id_from_stats_key,
    server_liveliness_key,
    server_query_key,
    server_queryable_key,
    server_stats_key,
    validate_name,
)


def test_keys_have_the_documented_form() -> None:
    assert (
        server_query_key("edge-a", SERVICE_SEGMENTATION, METHOD_INFER)
        == "edgeis/v1/srv/edge-a/edgeis.Segmentation/Infer"
    )
    assert (
        server_queryable_key("edge-a", SERVICE_SEGMENTATION)
        == "edgeis/v1/srv/edge-a/edgeis.Segmentation/*"
    )
    assert server_liveliness_key("edge-a") == "edgeis/v1/alive/edge-a"
    assert server_stats_key("edge-a") == "edgeis/v1/stats/edge-a"
    assert LIVELINESS_PATTERN == "edgeis/v1/alive/*"
    assert STATS_PATTERN == "edgeis/v1/stats/*"


def test_keys_parse_back() -> None:
    key = server_query_key("gpu_0.lab", SERVICE_SEGMENTATION, "Hello")
    assert parse_query_key(key) == ("gpu_0.lab", SERVICE_SEGMENTATION, "Hello")
    assert server_id_from_liveliness_key(server_liveliness_key("x")) == "x"
    assert server_id_from_stats_key(server_stats_key("y-1")) == "y-1"


@pytest.mark.parametrize(
    "key",
    [
        "edgeis/v1/srv/edge-a/edgeis.Segmentation",
        "edgeis/v1/srv/edge-a/edgeis.Segmentation/Infer/extra",
        "edgeis/v2/srv/edge-a/edgeis.Segmentation/Infer",
        "edgeis/v1/alive/edge-a/edgeis.Segmentation/Infer",
        "",
    ],
)
def test_parse_query_key_refuses_other_layouts(key: str) -> None:
    with pytest.raises(InvalidKey) as caught:
        parse_query_key(key)
    assert str(caught.value) == (
        f"{key!r} is not a request key (edgeis/v1/srv/<server>/<svc>/<method>)"
    )
    assert isinstance(caught.value, ProtocolError)
    assert caught.value.status == StatusCode.INVALID_ARGUMENT


def test_parse_query_key_refuses_bad_chunks() -> None:
    with pytest.raises(InvalidKey, match=r"^server_id '\*' is not a valid name"):
        parse_query_key("edgeis/v1/srv/*/edgeis.Segmentation/Infer")
    with pytest.raises(InvalidKey, match=r"^method '' is not a valid name"):
        parse_query_key("edgeis/v1/srv/a/edgeis.Segmentation/")


@pytest.mark.parametrize(
    ("key", "message"),
    [
        ("edgeis/v1/alive/", "server_id '' is not a valid name"),
        ("edgeis/v1/alive/a/b", "server_id 'a/b' is not a valid name"),
        ("edgeis/v1/stats/a", "'edgeis/v1/stats/a' does not start with 'edgeis/v1/alive/'"),
    ],
)
def test_liveliness_key_parsing_refuses_bad_keys(key: str, message: str) -> None:
    with pytest.raises(InvalidKey) as caught:
        server_id_from_liveliness_key(key)
    assert str(caught.value).startswith(message)


@pytest.mark.parametrize("name", ["a", "edge-A_1.x", "z" * 64, "..", "0"])
def test_valid_names(name: str) -> None:
    assert validate_name("server_id", name) == name


@pytest.mark.parametrize(
    "name", ["", "z" * 65, "a b", "a/b", "*", "**", "a$b", "a?b", "a#b", "é", "a\n", 3, None]
)
def test_invalid_names_are_refused_naming_their_kind(name: object) -> None:
    with pytest.raises(InvalidKey) as caught:
        validate_name("client_id", name)  # type: ignore[arg-type]
    assert str(caught.value) == (
        f"client_id {name!r} is not a valid name (1..64 characters of A-Z a-z 0-9 _ . -)"
    )


def test_key_builders_validate_every_name() -> None:
    with pytest.raises(InvalidKey, match=r"^service 'a/b'"):
        server_query_key("edge", "a/b", "Infer")
    with pytest.raises(InvalidKey, match=r"^method '\*'"):
        server_query_key("edge", SERVICE_SEGMENTATION, "*")
    with pytest.raises(InvalidKey, match=r"^server_id 'a b'"):
        server_queryable_key("a b", SERVICE_SEGMENTATION)
    with pytest.raises(InvalidKey, match=r"^server_id ''"):
        server_liveliness_key("")
    with pytest.raises(InvalidKey, match=r"^server_id '\*\*'"):
        server_stats_key("**")


def test_v2_request_keys_carry_the_client_id_and_parse_back() -> None:
    from edgeis.protocol import client_query_key, client_queryable_key, parse_request_key

    key = client_query_key("edge-a", "cam-1", SERVICE_SEGMENTATION, METHOD_INFER)
    assert key == "edgeis/v2/srv/edge-a/cam-1/edgeis.Segmentation/Infer"
    assert client_queryable_key("edge-a", SERVICE_SEGMENTATION) == (
        "edgeis/v2/srv/edge-a/*/edgeis.Segmentation/*"
    )
    parsed = parse_request_key(key)
    assert (parsed.server_id, parsed.client_id, parsed.method, parsed.layout) == (
        "edge-a", "cam-1", METHOD_INFER, 2
    )  # fmt: skip
    old = parse_request_key(server_query_key("edge-a", SERVICE_SEGMENTATION, METHOD_INFER))
    assert (old.server_id, old.client_id, old.layout) == ("edge-a", None, 1)


@pytest.mark.parametrize(
    "key",
    [
        "edgeis/v2/srv/edge-a/edgeis.Segmentation/Infer",  # v2 without a client chunk
        "edgeis/v2/srv/edge-a/*/edgeis.Segmentation/Infer",
        "edgeis/v2/srv/edge-a/cam 1/edgeis.Segmentation/Infer",
        "edgeis/v1/srv/edge-a/cam-1/edgeis.Segmentation/Infer",  # v1 with one chunk too many
        "edgeis/v3/srv/edge-a/cam-1/edgeis.Segmentation/Infer",
    ],
)
def test_parse_request_key_refuses_other_layouts(key: str) -> None:
    from edgeis.protocol import parse_request_key

    with pytest.raises(InvalidKey):
        parse_request_key(key)


def test_a_bad_key_error_does_not_echo_the_key() -> None:
    from edgeis.protocol import parse_request_key

    with pytest.raises(InvalidKey) as caught:
        parse_request_key("edgeis/v2/srv/" + "/home/server/secret")
    assert "/home" not in str(caught.value)
