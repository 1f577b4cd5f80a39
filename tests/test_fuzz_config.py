"""Random runtime configs: hypothesis-made TOML documents (random keys, wrong types, unknown
actors and classes, bad values, missing sections), the shipped configs mutated, text flipped,
and random ``--set`` overrides. Each one either loads or raises :class:`ConfigError` whose
message names the file (or the override) and the key; never another exception.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from moka_rt.runtime.config import BUILTIN_ACTORS, LoadedConfig, load_config, validate_config
from moka_rt.runtime.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
SHIPPED = sorted((REPO / "configs").rglob("*.toml"))
SETTINGS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
PER_SHIPPED = settings(SETTINGS, max_examples=25)
"""Examples per shipped config (there are about a dozen)."""

# -- a small TOML writer (inline tables: every document is one line per top-level key) ----------


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int | str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"


def toml_document(doc: dict[str, Any]) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in doc.items())


# -- strategies ---------------------------------------------------------------------------------

KNOWN_KEYS = [
    *BUILTIN_ACTORS,
    "runtime", "groups", "actors", "classes", "namespace", "listen", "connect", "mode", "clock",
    "lease_ms", "job", "security", "zenoh", "restart", "remote", "env", "task", "seed", "vlm",
    "backend", "period_ms", "run_on_start", "root", "tls", "auth", "writers", "log_level",
]  # fmt: skip
CLASS_PATHS = [
    "actors.sim:SimActor", "actors.sim:SimConfig", "actors.sim:Nope", "json:loads",
    "moka_rt.msgs:Msg", "nomod_fuzz:Actor", ".relative:Actor", "..:X", "a..b:C", "x:", ":y",
    "a:b:c", "no colon", "tests.toy_actors:Missing", "", "actors/sim.py:SimActor",
]  # fmt: skip
OVERRIDE_KEYS = [
    "runtime.clock", "runtime.lease_ms", "sim.seed", "groups.world.actors", "groups.world",
    "runtime", "sim", "reasoning.vlm.backend", "x.y.z", "runtime.security.tls.mutual",
    "orchestrator.attempts", "groups.new.actors",
]  # fmt: skip
names = st.one_of(st.sampled_from(KNOWN_KEYS), st.text(min_size=0, max_size=8))
scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(),
    st.text(max_size=12),
    st.sampled_from(CLASS_PATHS + list(BUILTIN_ACTORS) + ["lockstep", "client", "peer"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(names, inner, max_size=4)),
    max_leaves=12,
)


@st.composite
def plausible_configs(draw) -> dict[str, Any]:
    """Mostly-shaped configs: groups of real or made-up actors, actor tables with random keys."""
    actors = draw(st.lists(st.one_of(st.sampled_from(list(BUILTIN_ACTORS)), names), max_size=4))
    groups: dict[str, Any] = {}
    for actor in actors:
        group = groups.setdefault(draw(names), {"actors": []})
        group["actors"].append(actor)
        if draw(st.booleans()):
            group.setdefault("classes", {})[actor] = draw(st.sampled_from(CLASS_PATHS))
        if draw(st.integers(0, 4)) == 0:
            group[draw(names)] = draw(values)
    doc: dict[str, Any] = {}
    if draw(st.booleans()):
        doc["groups"] = groups
    if draw(st.booleans()):
        doc["runtime"] = draw(st.dictionaries(names, values, max_size=4))
    for actor in draw(st.lists(st.sampled_from(actors or ["sim"]), max_size=3)):
        doc[actor] = draw(st.one_of(st.dictionaries(names, values, max_size=4), values))
    doc.update(draw(st.dictionaries(names, values, max_size=2)))
    return doc


# -- the property ---------------------------------------------------------------------------------


def loads_or_names_the_fault(path: Path, overrides: tuple[str, ...] = ()) -> LoadedConfig | None:
    try:
        return load_config(path, overrides)
    except ConfigError as exc:
        message = str(exc)
        assert message.strip(), "an empty config error"
        assert str(path) in message or "--set" in message, message
        return None


@SETTINGS
@given(doc=st.dictionaries(names, values, max_size=6))
def test_random_documents_load_or_raise_a_config_error(tmp_path_factory, doc):
    path = tmp_path_factory.mktemp("cfg") / "random.toml"
    path.write_text(toml_document(doc))
    loads_or_names_the_fault(path)


@SETTINGS
@given(doc=plausible_configs())
def test_plausible_configs_load_or_raise_a_config_error(tmp_path_factory, doc):
    path = tmp_path_factory.mktemp("cfg") / "plausible.toml"
    path.write_text(toml_document(doc))
    loads_or_names_the_fault(path)


def paths_of(tree: Any, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = [prefix] if prefix else []
    if isinstance(tree, dict):
        for key, value in tree.items():
            out += paths_of(value, (*prefix, key))
    return out


def mutate(raw: dict[str, Any], path: tuple[str, ...], how: str, value: Any) -> None:
    *parents, last = path
    table = raw
    for part in parents:
        table = table[part]
    if how == "delete":
        del table[last]
    elif how == "replace":
        table[last] = value
    elif how == "unknown":
        target = table[last]
        if isinstance(target, dict):
            target["fuzz_unknown_key"] = value
        else:
            table["fuzz_unknown_key"] = value
    else:
        table[last + "_x"] = table.pop(last)


@pytest.mark.parametrize("shipped", SHIPPED, ids=lambda p: p.name)
@PER_SHIPPED
@given(data=st.data())
def test_mutated_shipped_configs_load_or_name_the_key(tmp_path_factory, shipped, data):
    raw = tomllib.loads(shipped.read_text())
    path = data.draw(st.sampled_from(paths_of(raw)))
    how = data.draw(st.sampled_from(["delete", "replace", "unknown", "rename"]))
    mutate(raw, path, how, data.draw(values))
    try:
        validate_config(raw, source=shipped.name)
    except ConfigError as exc:
        message = str(exc)
        assert shipped.name in message, message
        mentioned = [p for p in (*path, "fuzz_unknown_key", path[-1] + "_x") if p in message]
        # The mutated key, or the table or group it decides about, is named.
        assert mentioned or "groups" in message, (path, how, message)


@pytest.mark.parametrize("shipped", SHIPPED, ids=lambda p: p.name)
@PER_SHIPPED
@given(data=st.data())
def test_flipped_text_of_shipped_configs_loads_or_raises_a_config_error(
    tmp_path_factory, shipped, data
):
    text = bytearray(shipped.read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(text) - 1))
        text[at] = data.draw(st.sampled_from(b"=[]{}\"'.,#\n 0aZ\x00\xff"))
    path = tmp_path_factory.mktemp("cfg") / shipped.name
    path.write_bytes(bytes(text))
    loads_or_names_the_fault(path)


@SETTINGS
@given(
    overrides=st.lists(
        st.one_of(
            st.builds(
                lambda k, v: f"{k}={v}",
                st.sampled_from(OVERRIDE_KEYS),
                st.one_of(st.text(max_size=10), st.sampled_from(["[1, 2]", "{}", '"x"', "nan"])),
            ),
            st.text(max_size=16),
        ),
        max_size=3,
    )
)
def test_random_overrides_load_or_raise_a_config_error(overrides):
    loads_or_names_the_fault(REPO / "configs/sim/drawer_closing.toml", tuple(overrides))


@pytest.mark.parametrize(
    ("doc", "key"),
    [
        ({"groups": {"g": {"actors": ["a/b"], "classes": {"a/b": "actors.sim:SimActor"}}}}, "a/b"),
        ({"runtime": {"namespace": "moka rt"}, "groups": {"g": {"actors": ["sim"]}}}, "namespace"),
        ({"groups": {"g": {"actors": ["x"], "classes": {"x": ".rel:X"}}}}, "groups.g"),
    ],
)
def test_names_that_cannot_become_keys_are_config_errors(doc, key):
    with pytest.raises(ConfigError, match=r"src\.toml") as exc:
        validate_config(doc, source="src.toml")
    assert key in str(exc.value)


@pytest.mark.parametrize(
    ("actor", "key"),
    [
        ("sim", "state_hz"),
        ("sim", "ik_hz"),
        ("sim", "control_period_ms"),
        ("sim", "width"),
        ("controller", "period_ms"),
        ("recorder", "period_ms"),
    ],
)
@pytest.mark.parametrize("value", [0, -1])
def test_values_that_would_stop_an_actor_are_config_errors(actor, key, value):
    # A zero period spins the event loop; a zero rate divides by zero in the actor's loop.
    doc = {"groups": {"g": {"actors": [actor]}}, actor: {key: value}}
    with pytest.raises(ConfigError, match=rf"src\.toml: key '{actor}\.{key}'"):
        validate_config(doc, source="src.toml")
