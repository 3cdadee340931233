"""Vehicle config loading, validation and the generated URDF."""

import numpy as np
import pinocchio as pin
import pytest

from allocator import ConfigError, load_vehicle
from allocator.model.urdf import vehicle_urdf
from tests.helpers import VEHICLE_PATH


def test_paper_vehicle(vehicle):
    assert vehicle.total_mass == 230.0
    assert (vehicle.platform_radius, vehicle.wheel_radius) == (0.3, 0.055)
    assert (vehicle.caster_offset, vehicle.caster_distance) == (0.02, 0.2159)
    np.testing.assert_allclose(np.degrees(vehicle.caster_angles), [45, 135, 225, 315])
    np.testing.assert_allclose(vehicle.torque_max, [20.0] * 8)
    assert vehicle.normal_load_static.sum() == pytest.approx(230.0 * 9.81)


def test_urdf_model_has_the_vehicles_mass_and_joints(vehicle):
    model = pin.buildModelFromXML(vehicle_urdf(vehicle), pin.JointModelPlanar())
    assert sum(inertia.mass for inertia in model.inertias) == pytest.approx(230.0)
    names = set(model.names)
    assert {f"{kind}_{i}" for kind in ("roll", "steer") for i in range(1, 5)} <= names
    assert model.nv == 11


@pytest.mark.parametrize(
    "edit, key",
    [
        (("wheel_radius = 0.055", "wheel_radius = -0.055"), "geometry.wheel_radius"),
        (("wheel_radius = 0.055", "wheel_raduis = 0.055"), "geometry.wheel_raduis"),
        (("total = 230.0", "total = 10.0"), "mass.total"),
        (
            (
                "caster_angles_deg = [45.0, 135.0, 225.0, 315.0]",
                "caster_angles_deg = [45.0, 135.0]",
            ),
            "geometry.caster_angles_deg",
        ),
        (("mu = 0.8", 'mu = "high"'), "contact.mu"),
    ],
)
def test_bad_config_names_file_key_and_value(tmp_path, edit, key):
    text = VEHICLE_PATH.read_text()
    assert edit[0] in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(ConfigError) as info:
        load_vehicle(path)
    assert info.value.key == key
    assert str(path) in str(info.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_vehicle(tmp_path / "absent.toml")
    (tmp_path / "broken.toml").write_text("name = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_vehicle(tmp_path / "broken.toml")
