"""The description YAML is the single source of truth: load, validate, derive."""
import copy
import math
import pathlib
import xml.etree.ElementTree as ET

import pytest
import yaml

from snake_description.description import (
    DEFAULT_DESCRIPTION_PATH,
    DescriptionError,
    box_inertia,
    load_description,
    parse_description,
)
from snake_description.urdf import generate_urdf

PACKAGE_DIR = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture
def raw():
    return yaml.safe_load(DEFAULT_DESCRIPTION_PATH.read_text())


def test_testbed_defaults():
    desc = load_description()
    assert desc.n_links == 9 and desc.n_joints == 8
    assert desc.joint_names == tuple(f'joint_{i}' for i in range(1, 9))
    assert desc.link.mass == pytest.approx(0.4)   # the paper's m per link
    assert desc.total_mass == pytest.approx(3.6)
    assert desc.link.inertia_zz == pytest.approx(
        box_inertia(desc.link.mass, desc.link.length, desc.link.width), rel=0.01)
    assert len(set(desc.can.node_ids)) == 9 and desc.can.bitrate == 1_000_000
    paper = desc.surface('paper_efficient')
    assert paper.ratio == pytest.approx(0.1)      # the paper's C_T/C_N = 0.1
    assert desc.surface() is desc.surfaces[desc.default_surface]


@pytest.mark.parametrize('mutate, key', [
    (lambda d: d['links'].pop('mass'), 'links.mass: missing'),
    (lambda d: d['links'].__setitem__('length', -0.1), 'links.length'),
    (lambda d: d['links'].__setitem__('inertia_zz', 1.0), 'links.inertia_zz'),
    (lambda d: d['joints']['names'].pop(), 'joints.names'),
    (lambda d: d['can'].__setitem__('node_ids', [1] * 9), 'can.node_ids'),
    (lambda d: d['surfaces'].__setitem__('default', 'ice'), 'surfaces.default'),
    (lambda d: d.__setitem__('schema_version', 99), 'schema_version'),
])
def test_invalid_description_names_the_key(raw, mutate, key):
    data = copy.deepcopy(raw)
    mutate(data)
    with pytest.raises(DescriptionError, match=key.replace('.', r'\.')):
        parse_description(data)


def test_unknown_surface_lists_known_ones():
    with pytest.raises(DescriptionError, match='paper_efficient'):
        load_description().surface('ice')


def test_unreadable_file_is_a_description_error(tmp_path):
    with pytest.raises(DescriptionError, match='cannot read'):
        load_description(tmp_path / 'absent.yaml')
    (tmp_path / 'bad.yaml').write_text('links: [unclosed')
    with pytest.raises(DescriptionError, match='not valid YAML'):
        load_description(tmp_path / 'bad.yaml')


def test_environment_override(tmp_path, monkeypatch, raw):
    data = copy.deepcopy(raw)
    data['robot_name'] = 'other_snake'
    path = tmp_path / 'other.yaml'
    path.write_text(yaml.safe_dump(data))
    monkeypatch.setenv('SNAKE_DESCRIPTION', str(path))
    assert load_description().robot_name == 'other_snake'


def test_overrides_rescale_consistently():
    desc = load_description().with_overrides(n_links=12, length=0.2, mass=1.0)
    assert desc.n_joints == 11 and desc.joint_names[-1] == 'joint_11'
    assert desc.can.node_ids == tuple(range(1, 13))
    assert desc.link.inertia_zz == pytest.approx(box_inertia(1.0, 0.2, desc.link.width))
    with pytest.raises(DescriptionError, match='links.count'):
        load_description().with_overrides(n_links=1)


def test_committed_urdf_matches_the_yaml():
    committed = (PACKAGE_DIR / 'urdf' / 'snake9.urdf').read_text()
    assert committed == generate_urdf(load_description()), (
        'urdf/snake9.urdf is stale: run python -m snake_description.urdf '
        'snake_description/urdf/snake9.urdf')


def test_urdf_structure():
    desc = load_description()
    robot = ET.fromstring(generate_urdf(desc).split('-->', 1)[1])
    links = robot.findall('link')
    revolute = [j for j in robot.findall('joint') if j.get('type') == 'revolute']
    assert len(links) == desc.n_links + 1      # + base_link
    assert [j.get('name') for j in revolute] == list(desc.joint_names)
    for joint in revolute:
        limit = joint.find('limit')
        assert float(limit.get('upper')) == pytest.approx(desc.limits.position)
        assert float(limit.get('effort')) == pytest.approx(desc.limits.torque)
    masses = [float(link.find('inertial/mass').get('value')) for link in links[1:]]
    assert math.fsum(masses) == pytest.approx(desc.total_mass)
