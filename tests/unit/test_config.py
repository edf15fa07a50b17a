"""The configuration refuses bad values with the field, the value and the allowed range."""
import math

import pytest

from wpmec_sim.config import ConfigError, WpmecConfig, apply_overrides, load_config, make_config


def test_defaults_are_model_md():
    cfg = make_config()
    assert (cfg.world.num_devices, cfg.world.num_uavs, cfg.world.num_aps) == (40, 4, 4)
    assert cfg.channel.ap_gain == 200.0 and cfg.uav.battery_capacity == 400.0
    assert cfg.uav.min_power_speed == pytest.approx(30.0, abs=0.01)


@pytest.mark.parametrize("override, words", [
    ("world.num_devices=0", ["world.num_devices", "0", "[1,"]),
    ("device.tx_power=-0.1", ["device.tx_power", "-0.1", "[0,"]),
    ("channel.ap_power=.nan", ["channel.ap_power", "nan", "finite"]),
    ("device.harvest_efficiency=1.5", ["device.harvest_efficiency", "1.5", "(0, 1]"]),
    ("device.harvest_efficiency=0", ["device.harvest_efficiency", "(0, 1]"]),
    ("uav.laser_efficiency=0", ["uav.laser_efficiency", "(0, 1]"]),
    ("world.slot_length=0", ["world.slot_length", "(0,"]),
    ("world.bogus=3", ["unknown key", "world.bogus"]),
    ("nosuch.key=3", ["unknown key", "nosuch"]),
    ("world.num_uavs=2.5", ["world.num_uavs", "integer"]),
    ("scheduling.tau_rule=best", ["scheduling.tau_rule", "exact"]),
    ("world.street_spacing=300", ["street_spacing", "whole blocks"]),
    ("device.speed_min=9", ["speed_min", "speed_max"]),
])
def test_bad_values_are_refused_by_name(override, words):
    with pytest.raises(ConfigError) as err:
        make_config(overrides=[override])
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_yaml_loading_and_overrides(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("world:\n  num_devices: 60\n  seed: 3\nuav:\n  battery_capacity: 300\n")
    cfg = load_config(p, ["world.num_uavs=6"])
    assert (cfg.world.num_devices, cfg.world.seed, cfg.world.num_uavs) == (60, 3, 6)
    assert cfg.uav.battery_capacity == 300.0


@pytest.mark.parametrize("text, words", [
    ("world: [1, 2]\n", ["world", "mapping"]),
    ("- 1\n- 2\n", ["mapping"]),
    ("world: {num_devices: lots}\n", ["world.num_devices", "lots"]),
    ("world: {num_devices: 5\n", ["not valid YAML"]),
    ("device: {tx_power: true}\n", ["device.tx_power"]),
])
def test_bad_yaml_is_refused_with_the_file_name(tmp_path, text, words):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(p)
    assert "bad.yaml" in str(err.value)
    for w in words:
        assert w in str(err.value)


@pytest.mark.parametrize("text, words", [
    ("world: {num_devices: null}\n", ["world.num_devices", "None"]),
    ("world: {num_devices: [1]}\n", ["world.num_devices", "[1]"]),
    ("world: {num_devices: {a: 1}}\n", ["world.num_devices"]),
    ("world: {num_devices: 1e400}\n", ["world.num_devices", "integer"]),
    ("world: {seed: 100000000000000000000000000}\n", ["world.seed", "out of range"]),
    ("world: {slot_length: .inf}\n", ["world.slot_length", "finite"]),
    ("uav: {battery_capacity: 2021-01-01}\n", ["uav.battery_capacity", "number"]),
    ("world: {laser_position: [1, 2]}\n", ["world.laser_position", "3 numbers"]),
    ("world: {laser_position: abc}\n", ["world.laser_position", "number"]),
    ("scheduling: {tau_rule: 3}\n", ["scheduling.tau_rule", "exact"]),
    ("world:\n", ["world", "mapping"]),
    ("&a [*a]\n", ["mapping"]),
    ("\x00", ["not valid YAML"]),
])
def test_wrong_types_in_yaml_are_refused_by_name(tmp_path, text, words):
    p = tmp_path / "types.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(p)
    assert "types.yaml" in str(err.value)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


@pytest.mark.parametrize("tag", [
    "!!python/object/apply:os.system ['touch {m}']",
    "!!python/object/apply:pathlib.Path.touch [!!python/object/apply:pathlib.Path ['{m}']]",
    "!!python/object/new:subprocess.Popen [['touch', '{m}']]",
])
def test_yaml_that_would_run_code_is_refused_and_runs_nothing(tmp_path, tag):
    """A configuration carrying a Python tag: refused as not valid YAML (the loader is
    yaml.safe_load), and the code did not run."""
    marker = tmp_path / "pwned"
    for text in (tag.format(m=marker) + "\n", "world: " + tag.format(m=marker) + "\n",
                 "world: {num_devices: " + tag.format(m=marker) + "}\n"):
        p = tmp_path / "evil.yaml"
        p.write_text(text)
        with pytest.raises(ConfigError) as err:
            load_config(p)
        assert "evil.yaml" in str(err.value) and "not valid YAML" in str(err.value)
        assert not marker.exists()


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.yaml")


def test_too_fast_devices_refused_before_anything_runs():
    with pytest.raises(ConfigError, match="street_spacing"):
        make_config(overrides=["device.speed_max=150", "device.speed_min=1"])


def test_replace_keeps_validation():
    cfg = WpmecConfig().replace(world__num_devices=7)
    assert cfg.world.num_devices == 7
    with pytest.raises(ConfigError):
        WpmecConfig().replace(world__num_devices=-7)
    assert not math.isnan(apply_overrides(cfg, {"world.seed": 2}).world.seed)


def test_a_key_given_twice_is_refused_not_silently_overwritten(tmp_path):
    p = tmp_path / "dup.yaml"
    p.write_text("world:\n  num_devices: 10\n  num_devices: 12\n")
    with pytest.raises(ConfigError, match=r"dup.yaml: .*'num_devices' given twice \(first on "
                                          r"line 2\) \(line 3"):
        load_config(p)


def test_yaml_errors_are_one_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("world:\n  num_devices: [1, 2\n")
    with pytest.raises(ConfigError) as err:
        load_config(p)
    assert "\n" not in str(err.value) and "line" in str(err.value), str(err.value)
