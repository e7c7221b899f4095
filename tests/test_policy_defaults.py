"""`--policy auto`: the env's [tasks] and the firmware model's [firmware.AUTOPILOT] overrides."""

from __future__ import annotations

import pytest

from mavtrack.policy import default_policy, firmware_overrides

FILE = """
default = "pursuit"
[tasks]
task2 = "residual-es"
evasive = "residual-pursuit"
[firmware.ardupilot]
task2 = "pursuit"
[firmware.px4]
evasive = "pursuit"
"""


def test_firmware_overrides_apply_only_to_their_autopilot(tmp_path) -> None:
    (tmp_path / "defaults.toml").write_text(FILE)
    assert default_policy("task2", tmp_path) == "residual-es"  # the env (mavtrack eval)
    assert default_policy("task2", tmp_path, "ardupilot") == "pursuit"
    assert default_policy("task2", tmp_path, "px4") == "residual-es"
    assert default_policy("evasive", tmp_path, "px4") == "pursuit"
    assert default_policy("evasive", tmp_path, "ardupilot") == "residual-pursuit"
    assert default_policy(None, tmp_path, "ardupilot") == "pursuit"  # a real vehicle
    assert default_policy("task1", tmp_path, "px4") == "pursuit"


def test_a_malformed_firmware_table_is_a_clear_error(tmp_path) -> None:
    (tmp_path / "defaults.toml").write_text('default = "pursuit"\n[firmware]\npx4 = 3\n')
    with pytest.raises(ValueError, match=r"\[firmware.AUTOPILOT\]"):
        firmware_overrides(tmp_path)


def test_the_shipped_defaults_keep_every_firmware_override_to_pursuit() -> None:
    """tools/choose_defaults.py --firmware-gap only ever withdraws a learned policy."""
    for table in firmware_overrides().values():
        assert set(table.values()) <= {"pursuit"}
