"""Layered configuration: order, schema validation, messages, round trip, derived parameters."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from asmc_link.common.config import (
    CONTROLLER_TYPES,
    DEFAULT_SCENARIO,
    ConfigError,
    defaults,
    dump_config,
    exit_on_config_error,
    instance_ports,
    list_scenarios,
    load_config,
    plant_params,
    register_controller_type,
    vehicle_params,
)


def write(tmp_path: Path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return str(p)


def err(**kw) -> ConfigError:
    with pytest.raises(ConfigError) as ei:
        load_config(**kw)
    return ei.value


# --- layering -----------------------------------------------------------------------------------------------


def test_defaults_load_and_validate():
    cfg = load_config()
    assert cfg["vehicle"]["profile"] == "paper"
    assert cfg["controller"]["type"] == "asmc"
    assert isinstance(cfg["run"]["seed"], int) and isinstance(cfg["run"]["speed"], float)
    # both profiles have the same keys and those are VehicleParams' fields
    d = defaults()["vehicle"]["profiles"]
    assert d["paper"].keys() == d["mambo"].keys()


def test_layer_order_set_beats_config_beats_scenario_beats_defaults(tmp_path):
    sc = write(tmp_path, "sc.yaml", """
        run: {speed: 2.0, seed: 7, hil_timeout_ms: 80.0}
        scenario: {duration_s: 12.0}
    """)
    cf = write(tmp_path, "cf.yaml", """
        run: {speed: 3.0, seed: 8}
    """)
    cfg = load_config(scenario=sc, config_file=cf, overrides=["run.speed=4"])
    assert cfg["run"]["speed"] == 4.0  # --set
    assert cfg["run"]["seed"] == 8  # --config
    assert cfg["run"]["hil_timeout_ms"] == 80.0  # scenario
    assert cfg["run"]["control_rate_hz"] == 200.0  # defaults
    assert cfg["scenario"]["duration_s"] == 12.0
    assert cfg["scenario"]["name"] == "sc"  # an unnamed scenario file is named after the file
    # later --set wins over earlier --set
    assert load_config(overrides=["run.speed=2", "run.speed=5"])["run"]["speed"] == 5.0


def test_mappings_merge_lists_replace(tmp_path):
    cf = write(tmp_path, "cf.yaml", """
        scenario:
          references:
            z: [[0, 1.0], [5, 0.4]]
        zenoh: {connect: ["tcp/10.0.0.1:7447"], config: {scouting: {multicast: {enabled: false}}}}
    """)
    cfg = load_config(config_file=cf, overrides=["zenoh.config.mode_x=1"])
    assert cfg["scenario"]["references"]["z"] == [[0.0, 1.0], [5.0, 0.4]]
    assert cfg["scenario"]["references"]["phi"] == [[0.0, 0.0]]  # untouched channel kept
    assert cfg["zenoh"]["connect"] == ["tcp/10.0.0.1:7447"]
    assert cfg["zenoh"]["config"] == {"scouting": {"multicast": {"enabled": False}}, "mode_x": 1}


def test_set_values_parsed_as_yaml():
    cfg = load_config(overrides=[
        "controller.asmc.channels.phi.alpha=1.5",
        "vehicle.profiles.paper.kfa_x=1e-7",  # YAML 1.2 float without a dot
        "sensors.mag.field_ned_gauss=[0.2, 0, 0.4]",
        "links.name=",
        "links.signing_key_file=/tmp/key file",
        "run.output_dir=no",  # YAML 1.2: a string, not false
        "disturbance.events=[{t_s: 1, duration_s: 0.5, force_up_n: -0.1}]",
    ])
    assert cfg["controller"]["asmc"]["channels"]["phi"]["alpha"] == 1.5
    assert cfg["vehicle"]["profiles"]["paper"]["kfa_x"] == 1e-7
    assert cfg["sensors"]["mag"]["field_ned_gauss"] == [0.2, 0.0, 0.4]
    assert cfg["links"]["name"] == ""
    assert cfg["links"]["signing_key_file"] == "/tmp/key file"
    assert cfg["run"]["output_dir"] == "no"
    zero3 = [0.0, 0.0, 0.0]
    assert cfg["disturbance"]["events"] == [{"t_s": 1.0, "duration_s": 0.5, "force_up_n": -0.1,
                                             "force_ned_n": zero3, "torque_body_n_m": zero3}]


def test_int_accepted_for_float_and_stored_as_float():
    cfg = load_config(overrides=["run.speed=2", "scenario.duration_s=30"])
    assert cfg["run"]["speed"] == 2.0 and isinstance(cfg["run"]["speed"], float)


# --- errors: each names the file, the key path and what was expected ----------------------------------------


def test_unknown_key_names_file_path_and_choices(tmp_path):
    f = write(tmp_path, "runs.yaml", """
        controller:
          asmc:
            channels:
              phi: {alfa: 3.0}
    """)
    e = err(config_file=f)
    msg = str(e)
    assert msg.startswith("config error: ")
    assert f in msg and "controller.asmc.channels.phi.alfa" in msg
    assert "unknown key" in msg and "alpha" in msg
    e = err(overrides=["bogus.key=1"])
    assert str(e).startswith("config error: --set: bogus")


def test_wrong_type(tmp_path):
    f = write(tmp_path, "t.yaml", "run: {speed: fast}\n")
    e = err(config_file=f)
    assert (e.source, e.path) == (f, "run.speed") and "expected a number" in str(e)
    e = err(overrides=["run.speed=true"])
    assert e.path == "run.speed" and "bool is not a number" in str(e)
    e = err(overrides=["run.seed=1.5"])
    assert e.path == "run.seed" and "expected an integer" in str(e)
    e = err(overrides=["run.mode=3"])
    assert e.path == "run.mode" and "expected a string" in str(e)
    e = err(overrides=["sensors.mag.field_ned_gauss=[0.2, 0.4]"])
    assert e.path == "sensors.mag.field_ned_gauss" and "3 numbers" in str(e)
    e = err(overrides=["sensors.mag.field_ned_gauss=[0.2, x, 0.4]"])
    assert e.path == "sensors.mag.field_ned_gauss[1]" and "expected a number" in str(e)
    e = err(overrides=["zenoh.connect=[1]"])
    assert e.path == "zenoh.connect[0]" and "expected a string" in str(e)
    e = err(overrides=["controller=asmc"])
    assert e.path == "controller" and "expected a mapping" in str(e)


def test_out_of_range_message_format(tmp_path):
    f = write(tmp_path, "runs.yaml", "controller: {asmc: {channels: {phi: {alpha: 0.3}}}}\n")
    e = err(config_file=f)
    assert str(e) == (f"config error: {f}: controller.asmc.channels.phi.alpha = 0.3: "
                      "expected a number in (0.5, 200] 1/s (eq. 17 needs alpha > 1/2; above 1/dt = 200 1/s the "
                      "Euler step of eq. 18 overshoots)")


@pytest.mark.parametrize("item, path, words", [
    ("vehicle.profiles.paper.mass_kg=0", "vehicle.profiles.paper.mass_kg", "> 0"),
    ("vehicle.profiles.mambo.w_max_rad_s=300", "vehicle.profiles.mambo.w_max_rad_s", "w_min_rad_s = 372.0"),
    ("vehicle.profiles.paper.u_max_psi=-1", "vehicle.profiles.paper.u_max_psi", "> 0"),
    ("uncertainty.inertia_scale=0", "uncertainty.inertia_scale", "> 0"),
    ("sensors.imu.gyro_noise_density_rad_s_rthz=-1", "sensors.imu.gyro_noise_density_rad_s_rthz", ">= 0"),
    ("sensors.sonar.outlier_prob=1.5", "sensors.sonar.outlier_prob", "[0, 1]"),
    ("sensors.sonar.rate_hz=60", "sensors.sonar.rate_hz", "divides run.control_rate_hz"),
    ("sensors.baro.rate_hz=0", "sensors.baro.rate_hz", "divides"),
    ("run.truth_rate_hz=30", "run.truth_rate_hz", "divides"),
    ("run.physics_rate_multiple=0", "run.physics_rate_multiple", "in [1, 20]"),
    ("run.actuator_delay_steps=2", "run.actuator_delay_steps", "0 or 1"),
    ("run.mode=fast", "run.mode", "lockstep, realtime"),
    ("run.speed=0", "run.speed", "in (0, 1000]"),
    ("run.speed=1e9", "run.speed", "in (0, 1000]"),
    ("controller.type=lqr", "controller.type", "asmc"),
    ("controller.saturation=soft", "controller.saturation", "tanh, hard"),
    ("controller.asmc.switching=sat", "controller.asmc.switching", "sign, tanh"),
    ("controller.asmc.channels.z.pi0=0.001", "controller.asmc.channels.z.pi0", "in [0.1, 20] m/s^2"),
    ("controller.asmc.channels.psi.kappa=0", "controller.asmc.channels.psi.kappa", "in [0.03, 10] s"),
    ("controller.smc.channels.theta.boundary_layer=0", "controller.smc.channels.theta.boundary_layer",
     "in (0, 10] rad/s"),
    ("links.hil_port=0", "links.hil_port", "1..65535"),
    ("links.gcs_port=70000", "links.gcs_port", "1..65535"),
    ("vehicle.profile=tiny", "vehicle.profile", "paper"),
    ("scenario.duration_s=0", "scenario.duration_s", "in (0, 86400]"),
])
def test_ranges(item, path, words):
    e = err(overrides=[item])
    assert e.source == "--set" and e.path == path and words in str(e), str(e)
    assert str(e).startswith(f"config error: --set: {path} = ")


def test_cross_key_ranges_pass_when_consistent():
    cfg = load_config(overrides=["run.control_rate_hz=300", "sensors.sonar.rate_hz=60",
                                 "sensors.baro.rate_hz=30",
                                 "run.truth_rate_hz=300"])
    assert cfg["sensors"]["sonar"]["rate_hz"] == 60.0
    # a later layer can fix what an earlier one broke: ranges are checked on the merged result
    cfg = load_config(overrides=["controller.asmc.channels.z.pi_min=0.5",
                                 "controller.asmc.channels.z.pi0=0.5"])
    assert cfg["controller"]["asmc"]["channels"]["z"]["pi0"] == 0.5


def test_range_error_names_the_layer_that_set_the_value(tmp_path):
    sc = write(tmp_path, "sc.yaml", "sensors: {sonar: {rate_hz: 60.0}}\n")
    e = err(scenario=sc)
    assert e.source == sc and e.path == "sensors.sonar.rate_hz"
    # the same value with a control rate it divides is fine; a --set of an unrelated key keeps the blame
    cfg = load_config(scenario=sc, overrides=["run.control_rate_hz=300"])
    assert cfg["sensors"]["sonar"]["rate_hz"] == 60.0
    e = err(scenario=sc, overrides=["run.seed=3"])
    assert e.source == sc and str(e).startswith(f"config error: {sc}: sensors.sonar.rate_hz = 60.0: ")


def test_controller_types_extensible():
    assert load_config(overrides=["controller.type=smc"])["controller"]["type"] == "smc"
    with pytest.raises(ConfigError):
        load_config(overrides=["controller.type=mpc"])
    register_controller_type("mpc")
    try:
        assert load_config(overrides=["controller.type=mpc"])["controller"]["type"] == "mpc"
    finally:
        CONTROLLER_TYPES.discard("mpc")


# --- free-form places -------------------------------------------------------------------------------------


def test_new_profile_needs_exactly_the_paper_keys(tmp_path):
    paper = defaults()["vehicle"]["profiles"]["paper"]
    body = "\n".join(f"      {k}: {v!r}" for k, v in paper.items())
    f = write(tmp_path, "p.yaml", "vehicle:\n  profile: heavy\n  profiles:\n    heavy:\n" + body + "\n")
    f2 = write(tmp_path, "p2.yaml", "vehicle:\n  profiles:\n    heavy:\n      mass_kg: 0.08\n")
    cfg = load_config(scenario=f, config_file=f2)
    assert vehicle_params(cfg).name == "heavy" and vehicle_params(cfg).mass_kg == 0.08

    e = err(overrides=["vehicle.profiles.tiny.mass_kg=0.05"])
    assert e.path == "vehicle.profiles.tiny" and "missing" in str(e) and "'paper' profile" in str(e)
    e = err(config_file=f, overrides=["vehicle.profiles.heavy.rotor_count=4"])
    assert e.path == "vehicle.profiles.heavy.rotor_count" and "unknown key" in str(e)
    e = err(overrides=["vehicle.profiles.paper.mass_kg=heavy"])
    assert e.path == "vehicle.profiles.paper.mass_kg" and "expected a number" in str(e)


def test_bad_profile_name(tmp_path):
    f = write(tmp_path, "v.yaml", "vehicle: {profile: mambo2}\n")
    e = err(config_file=f)
    assert e.source == f and e.path == "vehicle.profile"
    assert "expected the name of a profile in vehicle.profiles (paper, mambo)" in str(e)


@pytest.mark.parametrize("events, path, words", [
    ("[{t_s: 1}]", "disturbance.events[0].duration_s", "missing"),
    ("[{duration_s: 1}]", "disturbance.events[0].t_s", "missing"),
    ("[{t_s: 1, duration_s: 0.3, force: 2}]", "disturbance.events[0].force", "unknown key"),
    ("[{t_s: 1, duration_s: 0}]", "disturbance.events[0].duration_s", "> 0"),
    ("[{t_s: -1, duration_s: 1}]", "disturbance.events[0].t_s", ">= 0"),
    ("[{t_s: 1, duration_s: 1}, {t_s: 2, duration_s: 1, force_ned_n: [1, 2]}]",
     "disturbance.events[1].force_ned_n", "3 numbers"),
    ("[{t_s: 1, duration_s: 1, torque_body_n_m: [0, a, 0]}]", "disturbance.events[0].torque_body_n_m[1]",
     "number"),
    ("[3]", "disturbance.events[0]", "expected a mapping"),
    ("{t_s: 1}", "disturbance.events", "expected a list"),
])
def test_bad_events(tmp_path, events, path, words):
    f = write(tmp_path, "ev.yaml", f"disturbance:\n  events: {events}\n")
    e = err(config_file=f)
    assert e.source == f and e.path == path and words in str(e), str(e)


@pytest.mark.parametrize("refs, path, words", [
    ("{z: [[1, 0.5]]}", "scenario.references.z[0][0]", "starts at t_s = 0"),
    ("{z: [[0, 0.5], [5, 1], [5, 0.2]]}", "scenario.references.z[2][0]", "strictly increasing"),
    ("{z: [[0, 0.5], [5, 1], [3, 0.2]]}", "scenario.references.z[2][0]", "strictly increasing"),
    ("{z: [[0, 0.5, 1]]}", "scenario.references.z[0]", "pair"),
    ("{z: []}", "scenario.references.z", "[t_s, value] pairs"),
    ("{z: 0.5}", "scenario.references.z", "[t_s, value] pairs"),
    ("{yaw: [[0, 0]]}", "scenario.references.yaw", "unknown key"),
    ("{phi: [[0, x]]}", "scenario.references.phi[0][1]", "number"),
    ("{phi: [[0, 2.0]]}", "scenario.references.phi[0][1]", "(-pi/2, pi/2)"),
    ("{z: [[0, -0.5]]}", "scenario.references.z[0][1]", ">= 0"),
])
def test_bad_references(tmp_path, refs, path, words):
    f = write(tmp_path, "refs.yaml", f"scenario:\n  references: {refs}\n")
    e = err(config_file=f)
    assert e.source == f and e.path == path and words in str(e), str(e)


def test_file_errors(tmp_path):
    e = err(config_file=str(tmp_path / "nope.yaml"))
    assert "nope.yaml" in str(e) and "no such file" in str(e)
    f = write(tmp_path, "bad.yaml", "run: {speed: [1\n")
    e = err(config_file=f)
    assert f in str(e) and "invalid YAML" in str(e)
    f = write(tmp_path, "list.yaml", "- 1\n- 2\n")
    assert "mapping at the top level" in str(err(config_file=f))
    e = err(scenario="no-such-scenario")
    assert "no such scenario" in str(e) and "paper-study" in str(e)
    e = err(overrides=["run.speed"])
    assert "key.path=value" in str(e)
    assert load_config(config_file=write(tmp_path, "empty.yaml", "# nothing\n")) == load_config()


# --- round trip, derived values -----------------------------------------------------------------------------


@pytest.mark.parametrize("scenario", [None, "paper-study", "hover-push"])
def test_dump_load_round_trip(tmp_path, scenario):
    cfg = load_config(scenario, overrides=["vehicle.profiles.paper.kfa_x=1e-7", "zenoh.config.a={b: [1, 2]}",
                                           "links.instance=2"])
    p = tmp_path / "config.yaml"
    dump_config(cfg, p, header="scenario: test")
    again = load_config(config_file=str(p))
    assert again == cfg
    assert {k: type(v) for k, v in again["run"].items()} == {k: type(v) for k, v in cfg["run"].items()}


def test_vehicle_and_plant_params():
    cfg = load_config("paper-study")
    nom, plant = vehicle_params(cfg), plant_params(cfg)
    assert nom.name == plant.name == "paper"
    assert nom.ixx_kg_m2 == 5.82e-5 and plant.ixx_kg_m2 == pytest.approx(1.5 * 5.82e-5)
    assert plant.mass_kg == nom.mass_kg
    cfg = load_config("hover-push")
    assert vehicle_params(cfg).name == "mambo"
    assert plant_params(cfg).mass_kg == pytest.approx(1.05 * 0.063)
    assert plant_params(cfg).izz_kg_m2 == vehicle_params(cfg).izz_kg_m2


def test_instance_ports():
    p = instance_ports(load_config(overrides=["links.instance=2"]))
    assert p == {"instance": 2, "sysid": 3, "compid": 1, "name": "mambo3", "host": "127.0.0.1",
                 "hil_port": 4562, "gcs_port": 14550, "api_port": 14542, "onboard_port": 14032}
    assert instance_ports(load_config(overrides=["links.name=alpha"]))["name"] == "alpha"
    e = err(overrides=["links.hil_port=65535", "links.instance=1"])
    assert e.path == "links.hil_port"


def test_default_scenario_is_shipped():
    assert DEFAULT_SCENARIO == "paper-study" and DEFAULT_SCENARIO in list_scenarios()


def test_exit_on_config_error(capsys):
    @exit_on_config_error
    def main():
        load_config(overrides=["run.speed=-1"])

    with pytest.raises(SystemExit) as ei:
        main()
    assert ei.value.code == 2
    out = capsys.readouterr()
    line = out.err.strip()
    assert "\n" not in line and line.startswith("config error: --set: run.speed = -1.0: expected a number in "
                                                 "(0, 1000] (real-time speed factor; 0 would stop the clock; "), line
    assert "Traceback" not in out.err


def test_exit_status_2_in_a_real_process():
    code = ("from asmc_link.common.config import exit_on_config_error, load_config\n"
            "exit_on_config_error(lambda: load_config(overrides=['run.mode=fast']))()\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "config error: --set: run.mode = 'fast': expected one of lockstep, realtime"]
