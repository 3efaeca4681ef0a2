"""Every number of the cell file is checked at load: NaN, infinities and values outside a key's
documented range are refused in one line naming the file, the key and the value, and so are broken
relations between values (a NaN floor would otherwise switch the table check off)."""

import dataclasses
import math
import subprocess
import sys
import tomllib
from typing import get_type_hints

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twin.config import DEFAULT_CELL_FILE, CellConfig, load_cell_config
from twin.errors import ConfigError

DEFAULT = tomllib.loads(DEFAULT_CELL_FILE.read_text())
EXAMPLES = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])  # tmp_path is reused: fine


def _numbers() -> list[tuple[str, str, int | None, float, float, bool]]:
    """(table, key, list index or None, lo, hi, integer?) for every number of the cell file."""
    numbers = []
    for table, cls in get_type_hints(CellConfig).items():
        if table == "source":
            continue
        hints = get_type_hints(cls)
        for spec in dataclasses.fields(cls):
            lo, hi = spec.metadata["range"]
            value = DEFAULT[table][spec.name]
            for index in range(len(value)) if isinstance(value, list) else [None]:
                numbers.append((table, spec.name, index, lo, hi, hints[spec.name] is int))
    return numbers


NUMBERS = _numbers()


def _toml_value(value) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return repr(value)


def _write(path, table: str, key: str, index: int | None, value) -> str:
    """The shipped cell file with one number replaced; returns the key as messages name it."""
    data = {name: dict(values) for name, values in DEFAULT.items()}
    if index is None:
        data[table][key] = value
    else:
        data[table][key] = [value if i == index else v for i, v in enumerate(data[table][key])]
    path.write_text("\n".join(f"[{name}]\n" + "\n".join(f"{k} = {_toml_value(v)}" for k, v in values.items())
                              for name, values in data.items()) + "\n")
    return f"{table}.{key}" + ("" if index is None else f"[{index}]")


@st.composite
def _bad_number(draw):
    table, key, index, lo, hi, integer = draw(st.sampled_from(NUMBERS))
    if integer:
        outside = st.integers(min_value=-2**63, max_value=int(lo) - 1) | st.integers(min_value=int(hi) + 1,
                                                                                    max_value=2**63 - 1)
    else:
        outside = (st.floats(max_value=lo, exclude_max=True, allow_nan=False, allow_infinity=False)
                   | st.floats(min_value=hi, exclude_min=True, allow_nan=False, allow_infinity=False))
    value = draw(st.sampled_from([math.nan, math.inf, -math.inf]) | outside)
    return table, key, index, value


@EXAMPLES
@given(_bad_number())
def test_a_nan_infinite_or_out_of_range_number_is_refused_naming_file_key_and_value(tmp_path, bad):
    table, key, index, value = bad
    path = tmp_path / "cell.toml"
    name = _write(path, table, key, index, value)
    with pytest.raises(ConfigError) as refused:
        load_cell_config(path)
    message = str(refused.value)
    assert "\n" not in message and message.startswith(f"{path}: {name} = {value!r}: expected"), message


@st.composite
def _number_in_range(draw):
    table, key, index, lo, hi, integer = draw(st.sampled_from(NUMBERS))
    value = draw(st.integers(int(lo), int(hi)) if integer else st.floats(lo, hi))
    return table, key, index, value


@EXAMPLES
@given(_number_in_range())
def test_a_number_in_its_range_loads_unless_a_relation_naming_it_breaks(tmp_path, change):
    table, key, index, value = change
    path = tmp_path / "cell.toml"
    name = _write(path, table, key, index, value)
    try:
        config = load_cell_config(path)
    except ConfigError as refused:
        assert "\n" not in str(refused) and name in str(refused) and "expected" in str(refused), str(refused)
        return
    loaded = getattr(getattr(config, table), key)
    assert (loaded if index is None else loaded[index]) == value


@pytest.mark.parametrize(
    ("table", "key", "index", "value", "message"),
    [
        ("workspace", "x_min", None, 0.2, "workspace.x_min = 0.2: expected below workspace.x_max = 0.15"),
        ("safety", "link_floor_z", None, -0.38,
         "safety.link_floor_z = -0.38: expected at or above the table top"),
        ("safety", "tool_box_min", 2, -0.4,
         "safety.tool_box_min[2] = -0.4: expected at or above the table top"),
        ("safety", "tool_box_max", 0, -0.5,
         "safety.tool_box_min[0] = -0.45: expected below safety.tool_box_max[0]"),
        ("safety", "max_override_pct", None, 0, "override_pct = 0.0: expected a finite number in [1, 100] %"),
        ("safety", "max_override_pct", None, 101, "max_override_pct = 101.0: expected a finite number in"),
        ("safety", "watchdog_s", None, 0.0, "watchdog_s = 0.0: expected a finite number in [0.01, 10] s"),
    ],
)
def test_relations_and_limits_that_matter_most(tmp_path, table, key, index, value, message):
    path = tmp_path / "cell.toml"
    _write(path, table, key, index, value)
    with pytest.raises(ConfigError) as refused:
        load_cell_config(path)
    assert message in str(refused.value)


def test_one_value_per_joint(tmp_path):
    path = tmp_path / "cell.toml"
    path.write_text(DEFAULT_CELL_FILE.read_text().replace("home_deg = [0.0, 0.0, 0.0, 0.0, -90.0, 0.0]",
                                                          "home_deg = [0.0, 0.0, 0.0, 0.0, -90.0]"))
    with pytest.raises(ConfigError, match=r"robot.home_deg = \[.*\]: expected 6 values, one per joint"):
        load_cell_config(path)


def test_the_cli_prints_a_bad_cell_value_as_one_line_and_exits_2(tmp_path):
    path = tmp_path / "cell.toml"
    _write(path, "safety", "link_floor_z", None, math.nan)
    result = subprocess.run([sys.executable, "-m", "twin.cli", "fk", "--cell", str(path), "--deg",
                             "0", "0", "0", "0", "-90", "0"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip() == (f"twin fk: error: {path}: safety.link_floor_z = nan: "
                                     f"expected a finite number in [-2, 2] m")
