"""The parameter file and schema: shipped defaults, strict types, named errors."""

from pathlib import Path

import pytest
import yaml

from throw_cell.params import (
    PARAMETERS,
    SPECS,
    build_config,
    default_params_file,
    load_config,
    read_params_file,
    resolve,
)

CONFIG = Path(__file__).resolve().parents[1] / "config" / "throw_cell.yaml"


def test_shipped_file_holds_exactly_the_schema_defaults():
    values = read_params_file(CONFIG)
    assert set(values) == set(SPECS)
    for spec in PARAMETERS:
        assert values[spec.name] == spec.default, spec.name
        assert type(values[spec.name]) is type(spec.default), spec.name


def test_installed_default_is_the_shipped_file():
    assert default_params_file().resolve() == CONFIG


def test_defaults_build_the_paper_configuration():
    config = load_config(CONFIG)
    assert config.arm.link_lengths == (1.0, 1.0, 0.2)
    assert config.task.landing_velocity == (2.0, -12.0)
    assert config.planner.release_x_range == (0.104, 0.47)
    assert config.trials == 2000


def write(tmp_path, parameters) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": parameters}}))
    return path


@pytest.mark.parametrize(("parameters", "message"), [
    ({"arm": {"gravity": 9}}, "parameter 'arm.gravity' must be double, got integer 9"),
    ({"arm": {"link_masses": [0.5, -0.5, 0.4]}}, "arm.link_masses must be positive"),
    ({"arm": {"link_lengths": [1.0, 1.0]}}, "'arm.link_lengths' must have 3 entries"),
    ({"arm": {"lenghts": [1.0, 1.0, 1.0]}}, "unknown parameter 'arm.lenghts'"),
    ({"planner": {"objective": "fast"}}, "'planner.objective' must be one of"),
    ({"planner": {"release_x_range": [0.4, 0.2]}}, "min < max"),
    ({"task": {"landing_velocity": [0.0, -12.0]}}, "v_x must be positive"),
    ({"task": {"landing_velocity": [2.0, 3.0]}}, "v_y must be negative"),
    ({"uncertainty": {"initial_angle_std": -0.1}}, "'uncertainty.initial_angle_std' = -0.1"),
    ({"montecarlo": {"trials": 0}}, "'montecarlo.trials' = 0 is outside"),
    ({"plant": {"link_mass_offset": [-0.6, 0.0, 0.0]}},
     r"plant\.\* makes an impossible arm: arm\.link_masses must be positive"),
    ({"plant": {"coulomb_friction": [0.1, -0.1, 0.0]}}, "'plant.coulomb_friction' = -0.1"),
])
def test_bad_values_name_the_parameter(tmp_path, parameters, message):
    with pytest.raises(ValueError, match=message):
        load_config(write(tmp_path, parameters))


def test_plant_parameters_make_the_simulated_arm(tmp_path):
    """plant.* in the /** section: the simulators' arm, which the planner's model lacks."""
    config = load_config(write(tmp_path, {"plant": {
        "link_mass_offset": [0.03, -0.025, 0.02], "torque_gain": [0.02, 0.0, 0.0],
        "coulomb_friction": [0.4, 0.3, 0.2], "release_delay": 0.001,
        "release_delay_jitter": 0.0002, "seed": 7}}))
    assert config.plant.errors == {"link_mass_1": 0.03, "link_mass_2": -0.025,
                                   "link_mass_3": 0.02, "torque_gain_1": 0.02,
                                   "release_delay": 0.001}
    assert config.plant.coulomb_friction == (0.4, 0.3, 0.2)
    assert (config.plant.release_delay_jitter, config.plant.seed) == (0.0002, 7)
    assert config.arm == load_config(CONFIG).arm  # the planner's model is unchanged
    assert load_config(CONFIG).plant.nominal


def test_plant_parameters_are_the_plant_error_they_build():
    from throw_cell.params import build_plant_error, plant_parameters
    from throw_sim.plant_error import draw_plant_error

    arm = load_config(CONFIG).arm
    plant = draw_plant_error(arm, {"link_mass_1": 0.01, "viscous_friction_2": 0.1,
                                   "torque_gain_3": 0.01}, seed=3)
    assert build_plant_error(resolve(plant_parameters(plant))) == plant
    assert set(plant.errors) == {"link_mass_1", "viscous_friction_2", "torque_gain_3"}


def test_partial_file_keeps_other_defaults(tmp_path):
    config = load_config(write(tmp_path, {"task": {"landing_x": 4.0}}))
    assert config.task.landing_x == 4.0
    assert config.task.landing_time == 2.5


@pytest.mark.parametrize(("text", "message"), [
    ("[1, 2", "not valid YAML"),
    ("[1, 2]", "must map node names to 'ros__parameters:' sections"),
    ("planner_node:\n  ros__parameters: {}\n", "needs a '/\\*\\*: ros__parameters:' mapping"),
    ("/**:\n  arm:\n    gravity: 9.81\n", "section '/\\*\\*' needs a 'ros__parameters:'"),
    ("/**:\n  ros__parameters:\n    arm:\n      gravity:\n",
     "parameter 'arm.gravity' \\(section '/\\*\\*'\\) has no value"),
])
def test_malformed_files(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_params_file(path)


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        read_params_file(tmp_path / "none.yaml")


def test_build_config_from_resolved_values():
    values = resolve({"arm.mass_model": "point_mass", "planner.objective": "coulomb"})
    config = build_config(values)
    assert config.arm.mass_model == "point_mass"
    assert config.planner.objective == "coulomb"


def test_node_sections_hold_the_nodes_defaults():
    from throw_cell import monte_carlo_node, planner_node, recorder_node, simulator_node

    document = yaml.safe_load(CONFIG.read_text())
    for module, name in ((planner_node, "planner_node"), (simulator_node, "simulator_node"),
                         (monte_carlo_node, "monte_carlo_node"),
                         (recorder_node, "recorder_node")):
        section = document[name]["ros__parameters"]
        assert section == {spec.name: spec.default for spec in module.NODE_PARAMETERS}, name


def test_the_recorder_profile_differs_from_the_cell_profile_only_in_its_lease():
    """config/fastdds_recorder.xml is config/fastdds.xml with a shorter participant lease
    (2 s against 10, announced every 0.5 s against 1): the rest must not drift apart."""
    import xml.etree.ElementTree as ElementTree

    def profile(name: str) -> tuple[dict[str, tuple[str, str]], str]:
        root = ElementTree.parse(CONFIG.parent / name).getroot()
        for element in root.iter():  # names and namespace aside
            element.attrib.pop("profile_name", None)
        discovery = next(e for e in root.iter() if e.tag.endswith("discovery_config"))
        lease = {child.tag.split("}")[1]: (child.findtext("{*}sec"), child.findtext("{*}nanosec"))
                 for child in list(discovery)}
        for child in list(discovery):
            discovery.remove(child)
        return lease, ElementTree.tostring(root, encoding="unicode")

    cell_lease, cell_rest = profile("fastdds.xml")
    recorder_lease, recorder_rest = profile("fastdds_recorder.xml")
    assert recorder_rest == cell_rest
    assert cell_lease == {"leaseDuration": ("10", "0"), "leaseAnnouncement": ("1", "0")}
    assert recorder_lease == {"leaseDuration": ("2", "0"),
                              "leaseAnnouncement": ("0", "500000000")}
