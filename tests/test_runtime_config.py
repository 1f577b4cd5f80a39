"""Config loading: typed decoding, errors naming file, key and expectation, overrides."""

from __future__ import annotations

import pytest

from moka_rt.runtime.config import ConfigError, apply_override, load_config
from tests.kernel_harness import write_config

BASE = """
[runtime]
namespace = "x"
clock = "lockstep"

[groups.a]
actors = ["echo"]
classes = { echo = "tests.toy_actors:Echo" }

[echo]
prefix = "p"
"""


def test_valid_config_decodes_with_defaults(tmp_path):
    cfg = load_config(write_config(tmp_path / "c.toml", BASE))
    assert cfg.runtime.namespace == "x" and cfg.runtime.clock == "lockstep"
    assert cfg.runtime.listen == ["tcp/127.0.0.1:7447"]
    assert cfg.groups["a"].restart == "never"
    spec = cfg.actors["echo"]
    assert spec.group == "a" and spec.config.prefix == "p" and spec.config.beat_hz == 20.0


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (BASE + "\n[runtime2]\n", "unknown top-level key 'runtime2'"),
        (
            BASE.replace('clock = "lockstep"', 'clock = "fast"'),
            "key 'runtime.clock': invalid value 'fast'; expected one of 'realtime', 'lockstep'",
        ),
        (
            BASE.replace('namespace = "x"', "namespace = 3"),
            "key 'runtime.namespace': expected `str`, got `int`",
        ),
        (
            BASE.replace('prefix = "p"', 'prefix = "p"\nbeat = 2'),
            "unknown key 'echo.beat'; allowed keys: prefix, beat_hz, marker_dir",
        ),
        (BASE.replace('actors = ["echo"]', 'actor = ["echo"]'), "unknown key 'groups.a.actor'"),
        (
            BASE.replace("[groups.a]\n", "[groups.a]\nrestart = 'always'\n"),
            "key 'groups.a.restart': invalid value 'always'",
        ),
        (
            '[runtime]\njob = "nobody"\n[groups.a]\nactors = ["echo"]\n'
            'classes = { echo = "tests.toy_actors:Echo" }\n',
            "runtime.job: 'nobody'",
        ),
        ('[groups.a]\nactors = ["mystery"]\n', "actor 'mystery' of group 'a' is not built in"),
        (
            '[groups.a]\nactors = ["e"]\nclasses = { e = "tests.toy_actors:Nope" }\n',
            "'tests.toy_actors:Nope' is not an Actor subclass",
        ),
        ("[runtime\n", "not valid TOML"),
        ("[runtime]\n", "[groups] must have at least one"),
    ],
)
def test_bad_configs_name_file_key_and_expectation(tmp_path, text, expected):
    path = write_config(tmp_path / "bad.toml", text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert expected in str(err.value)
    assert str(path) in str(err.value)


def test_overrides_are_typed_and_validated(tmp_path):
    path = write_config(tmp_path / "c.toml", BASE)
    cfg = load_config(path, ["echo.beat_hz=5", "runtime.lease_ms=1000", "echo.prefix=plain words"])
    assert cfg.actors["echo"].config.beat_hz == 5.0
    assert cfg.runtime.lease_ms == 1000
    assert cfg.actors["echo"].config.prefix == "plain words"
    with pytest.raises(ConfigError, match=r"unknown key 'echo.nope'"):
        load_config(path, ["echo.nope=1"])
    with pytest.raises(ConfigError, match=r"runtime.lease_ms"):
        load_config(path, ["runtime.lease_ms=fast"])
    with pytest.raises(ConfigError, match=r"expected key.path=value"):
        load_config(path, ["no-equals-sign"])


def test_override_through_a_value_is_an_error():
    raw = {"runtime": {"namespace": "x"}}
    with pytest.raises(ConfigError, match=r"runtime.namespace .* is a value"):
        apply_override(raw, "runtime.namespace.deep=1")
    apply_override(raw, "new.table.key=[1, 2]")
    assert raw["new"]["table"]["key"] == [1, 2]


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"no such config file"):
        load_config(tmp_path / "absent.toml")
