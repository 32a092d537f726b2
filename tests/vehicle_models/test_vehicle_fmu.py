"""FmuVehicle on the project's AUV FMU: frame conversion, eq. (14) plumbing, errors for broken FMUs and
mappings."""

import math
import re
import zipfile

import numpy as np
import pytest

from fmus.auv import MAPPING, parameter_set
from hil.errors import BadInputError
from hil.frames import Pose
from vehicle_models.base import VehicleInputs, VehicleModel
from vehicle_models.coupling import wrench_transform
from vehicle_models.fmu import FmuVehicle, VehicleMapping

BLUEROV2 = parameter_set("bluerov2_heavy").parameters
NEUTRAL = {**BLUEROV2, "volume": BLUEROV2["mass"] / BLUEROV2["rho"]}


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def auv_fmu(request, fmu_dir):
    return fmu_dir / f"auv_fmi{request.param}.fmu"


def test_reset_pose_round_trips_through_the_ned_fmu(auv_fmu):
    vehicle = FmuVehicle(auv_fmu, MAPPING, parameters=NEUTRAL)
    assert isinstance(vehicle, VehicleModel)
    pose = Pose.from_rpy([1.0, -2.0, 3.0], [0.1, -0.2, 0.7])
    vehicle.reset(pose)
    assert vehicle.state.pose.position == pytest.approx(pose.position, abs=1e-12)
    assert vehicle.state.pose.rotation == pytest.approx(pose.rotation, abs=1e-12)
    assert vehicle.state.twist == pytest.approx(np.zeros(6), abs=1e-15)
    # inside, the FMU holds NED: n = x, e = -y, d = -z
    vr = {v.name: v.valueReference for v in vehicle.model_description.modelVariables}
    get = vehicle.fmu.getReal if auv_fmu.name == "auv_fmi2.fmu" else vehicle.fmu.getFloat64
    assert get([vr["n"], vr["e"], vr["d"]]) == pytest.approx([1.0, 2.0, -3.0], abs=1e-12)
    vehicle.close()


def test_forward_thrust_moves_along_the_heading_and_a_heavy_vehicle_sinks(fmu_dir):
    vehicle = FmuVehicle(fmu_dir / "auv_fmi2.fmu", MAPPING, parameters=BLUEROV2)
    yaw = 0.6
    vehicle.reset(Pose.from_rpy([0.0, 0.0, -1.0], [0.0, 0.0, yaw]))
    for _ in range(66):
        state = vehicle.step(1 / 33, VehicleInputs(control_wrench=np.array([20.0, 0, 0, 0, 0, 0])))
    direction = state.pose.position[:2] / np.linalg.norm(state.pose.position[:2])
    assert direction == pytest.approx(
        [math.cos(yaw), math.sin(yaw)], abs=1e-3
    )  # z-up yaw is counter-clockwise
    assert state.twist[:2] @ direction > 0.2
    assert state.pose.position[2] < -1.0  # W > B (0.98 N): it sinks, world z up
    assert state.twist[2] < 0
    vehicle.close()


def test_arm_wrench_goes_through_eq14_into_the_vehicle(fmu_dir):
    """The same wrench given as the arm's f_b (mounted off-centre and rotated) or as the equivalent body
    wrench gives the same motion: FmuVehicle maps f_b with eq. (14) and nothing else."""
    mount = Pose.from_rpy([0.2, 0.0, -0.15], [0.0, 0.0, math.pi / 2])
    f_b = np.array([3.0, -1.0, 2.0, 0.1, 0.0, -0.2])
    runs = []
    for inputs in (
        VehicleInputs(arm_wrench=f_b),
        VehicleInputs(control_wrench=wrench_transform(mount) @ f_b),
    ):
        vehicle = FmuVehicle(fmu_dir / "auv_fmi2.fmu", MAPPING, parameters=NEUTRAL, arm_mount=mount)
        vehicle.reset(Pose())
        runs.append([vehicle.step(1 / 33, inputs).pose.position for _ in range(50)])
        vehicle.close()
    assert np.abs(np.array(runs[0]) - np.array(runs[1])).max() < 1e-12
    assert np.linalg.norm(runs[0][-1]) > 0.01


def test_world_disturbance_force_pushes_in_world_axes(fmu_dir):
    vehicle = FmuVehicle(fmu_dir / "auv_fmi2.fmu", MAPPING, parameters=NEUTRAL)
    # heading +90 deg (towards world +y): a world +y force is a pure surge force, so the vehicle moves along
    # world +y only; with the surge damping d u + d2 u^2 = 10 N it nears u = 0.22 m/s
    vehicle.reset(Pose.from_rpy([0, 0, 0], [0, 0, math.pi / 2]))
    for _ in range(330):
        state = vehicle.step(1 / 33, VehicleInputs(disturbance=np.array([0.0, 10.0, 0, 0, 0, 0])))
    d1, d2 = NEUTRAL["d_lin_u"], NEUTRAL["d_quad_u"]
    assert state.twist[1] == pytest.approx((-d1 + math.sqrt(d1 * d1 + 40 * d2)) / (2 * d2), rel=1e-6)
    assert abs(state.pose.position[0]) < 1e-9 and abs(state.twist[0]) < 1e-9
    vehicle.close()


def test_a_current_set_mid_run_carries_the_vehicle_with_the_water(fmu_dir, tmp_path):
    """set_current: the FMU's current inputs get the world current in NED (n = x, e = -y, d = -z, by hand),
    the same as a current given at construction; a neutral vehicle at rest, with no input, then drifts with
    the water: drag acts on the velocity relative to the water, so its world velocity tends to the current
    (quadratic drag: within 0.015 m/s after 10 s, slower the closer)."""
    vehicle = FmuVehicle(fmu_dir / "auv_fmi2.fmu", MAPPING, parameters=NEUTRAL)
    vehicle.reset(Pose())
    vr = {v.name: v.valueReference for v in vehicle.model_description.modelVariables}
    current_vrs = [vr["current_n"], vr["current_e"], vr["current_d"]]
    still = VehicleInputs()
    for _ in range(33):
        state = vehicle.step(1 / 33, still)
    assert np.all(state.twist == 0.0) and np.all(state.pose.position == 0.0)  # still water: at rest
    current = np.array([0.3, -0.2, 0.05])
    vehicle.set_current(current)
    assert vehicle.fmu.getReal(current_vrs) == [0.3, 0.2, -0.05]
    for _ in range(330):
        state = vehicle.step(1 / 33, still)
    assert state.twist[:3] == pytest.approx(current, abs=0.015)
    vehicle.close()
    at_construction = FmuVehicle(fmu_dir / "auv_fmi2.fmu", MAPPING, parameters=NEUTRAL, current=current)
    at_construction.reset(Pose())
    assert at_construction.fmu.getReal(current_vrs) == [0.3, 0.2, -0.05]
    at_construction.close()
    no_current = tmp_path / "no_current.toml"
    no_current.write_text(
        "\n".join(line for line in MAPPING.read_text().splitlines() if not line.startswith("current"))
    )
    with pytest.raises(BadInputError, match="maps no current input"):
        FmuVehicle(fmu_dir / "auv_fmi2.fmu", no_current).set_current(current)


def test_nan_input_is_rejected_naming_the_field(fmu_dir):
    vehicle = FmuVehicle(fmu_dir / "auv_fmi2.fmu", MAPPING)
    vehicle.reset(Pose())
    with pytest.raises(ValueError, match=r"inputs\.disturbance contains NaN"):
        vehicle.step(1 / 33, VehicleInputs(disturbance=np.array([0, 0, np.nan, 0, 0, 0])))
    with pytest.raises(ValueError, match="dt must be > 0"):
        vehicle.step(0.0, VehicleInputs())
    vehicle.close()


# ---- broken FMUs and wrong mappings ----


def _rewrite(src, dst, xml_edit=None, drop_binaries=False):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml" and xml_edit:
                data = xml_edit(data.decode()).encode()
            if drop_binaries and item.filename.startswith("binaries/"):
                continue
            zout.writestr(item, data)
    return dst


def test_model_exchange_only_fmu_is_refused(fmu_dir, tmp_path):
    def to_me(xml):
        return re.sub(r"<CoSimulation [^>]*/>", '<ModelExchange modelIdentifier="auv_fmi2"/>', xml)

    broken = _rewrite(fmu_dir / "auv_fmi2.fmu", tmp_path / "me.fmu", to_me)
    with pytest.raises(BadInputError, match="model exchange only; FmuVehicle needs a co-simulation FMU"):
        FmuVehicle(broken, MAPPING)


def test_unsupported_fmi_version_is_refused(fmu_dir, tmp_path):
    broken = _rewrite(
        fmu_dir / "auv_fmi2.fmu",
        tmp_path / "v1.fmu",
        lambda x: x.replace('fmiVersion="2.0"', 'fmiVersion="1.0"'),
    )
    with pytest.raises(BadInputError, match="unsupported FMI version 1.0 .*supports 2.0, 3.0"):
        FmuVehicle(broken, MAPPING)


def test_missing_platform_binary_is_refused(fmu_dir, tmp_path):
    broken = _rewrite(fmu_dir / "auv_fmi3.fmu", tmp_path / "nobin.fmu", drop_binaries=True)
    with pytest.raises(
        BadInputError, match=r"missing platform binary binaries/x86_64-linux/auv_fmi3\.so .*none"
    ):
        FmuVehicle(broken, MAPPING)


def test_not_an_fmu_and_missing_file(tmp_path):
    junk = tmp_path / "junk.fmu"
    junk.write_bytes(b"\x00" * 10)
    with pytest.raises(BadInputError, match="not a readable FMU"):
        FmuVehicle(junk, MAPPING)
    with pytest.raises(BadInputError, match="no such FMU file"):
        FmuVehicle(tmp_path / "nope.fmu", MAPPING)


def test_wrong_mapping_lists_every_problem(fmu_dir, tmp_path):
    text = MAPPING.read_text()
    text = text.replace('x = "n"', 'x = "north"')  # unknown variable
    text = text.replace('tz = "tau_r_N"', 'tz = "yaw"')  # an output used as an input: wrong causality
    text = text.replace('w = "q0_w"', 'w = "tau_d_X"')  # an input used as an initial parameter
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[parameters]\nmass = 13.5\n")
    with pytest.raises(BadInputError) as info:
        FmuVehicle(fmu_dir / "auv_fmi2.fmu", bad, parameters={"no_such": 1.0})
    message = str(info.value)
    assert "4 problem(s)" in message
    assert "output variable 'north' does not exist in the FMU" in message
    assert "input variable 'yaw' has causality 'output', needs input" in message
    assert "initial variable 'tau_d_X' has causality 'input', needs parameter" in message
    assert "parameter override 'no_such' is not a parameter of the FMU" in message


def test_malformed_mapping_file_lists_every_problem(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'frame = "enu"\ncolour = 1\n[outputs]\nposition = { x = "n", y = "e" }\nvelocity_frame = "inertial"\n'
        '[inputs]\ncontrol_wrench = { fx = "X", fw = "W" }\n'
    )
    with pytest.raises(BadInputError) as info:
        VehicleMapping.from_toml(bad)
    message = str(info.value)
    for expected in (
        "frame must be one of ['ned', 'zup'], got 'enu'",
        "unknown key 'colour'",
        "outputs.position is missing components ['z']",
        "outputs.velocity_frame must be 'body' or 'world', got 'inertial'",
        "inputs.control_wrench has unknown components ['fw']",
    ):
        assert expected in message
    bad.write_text("frame = ")
    with pytest.raises(BadInputError, match="not valid TOML"):
        VehicleMapping.from_toml(bad)


@pytest.mark.parametrize("fmi", [2, 3])
def test_parameters_the_fmu_refuses_give_its_own_message(fmu_dir, fmi):
    vehicle = FmuVehicle(fmu_dir / f"auv_fmi{fmi}.fmu", MAPPING, parameters={"mass": -1.0})
    with pytest.raises(BadInputError, match="failed to initialise.*parameter mass must be > 0, got -1"):
        vehicle.reset(Pose())
    vehicle.close()
    asym = FmuVehicle(fmu_dir / f"auv_fmi{fmi}.fmu", MAPPING, parameters={"MA_12": 5.0})
    with pytest.raises(BadInputError, match="added mass must be symmetric: MA_12 = 5 but MA_21 = 6.8773"):
        asym.reset(Pose())
    asym.close()


def test_fmu_whose_binary_is_not_a_library_is_refused_at_reset(fmu_dir, tmp_path):
    broken = tmp_path / "garbage.fmu"
    with zipfile.ZipFile(fmu_dir / "auv_fmi2.fmu") as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = b"this is not an ELF file" if item.filename.endswith(".so") else zin.read(item.filename)
            zout.writestr(item, data)
    vehicle = FmuVehicle(broken, MAPPING)  # the archive and its description are fine
    with pytest.raises(BadInputError, match="garbage.fmu failed to initialise"):
        vehicle.reset(Pose())
    vehicle.close()
