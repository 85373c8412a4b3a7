"""Generate the URDF from the description, so the two cannot drift.

The planar snake is a chain ``link_1`` (tail) .. ``link_n`` (head) along +x,
joined by revolute joints about z. ``base_link`` is ``link_1``'s rear end.
Written with xml.etree (standard library): no xacro on pip-only machines.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from .description import SnakeDescription


def _fmt(value: float) -> str:
    return f'{value:.9g}'


def generate_urdf(desc: SnakeDescription) -> str:
    """URDF text for ``desc``: links tail to head, joints ``desc.joint_names``."""
    robot = ET.Element('robot', name=desc.robot_name)
    L, w, m = desc.link.length, desc.link.width, desc.link.mass
    ET.SubElement(robot, 'link', name='base_link')
    for i in range(1, desc.n_links + 1):
        link = ET.SubElement(robot, 'link', name=f'link_{i}')
        inertial = ET.SubElement(link, 'inertial')
        ET.SubElement(inertial, 'origin', xyz=f'{_fmt(L / 2)} 0 0', rpy='0 0 0')
        ET.SubElement(inertial, 'mass', value=_fmt(m))
        # ixx/iyy of a box of height w; only izz enters the planar dynamics.
        ixx = m * (2 * w * w) / 12.0
        iyy = m * (L * L + w * w) / 12.0
        ET.SubElement(inertial, 'inertia', ixx=_fmt(ixx), ixy='0', ixz='0', iyy=_fmt(iyy),
                      iyz='0', izz=_fmt(desc.link.inertia_zz))
        for tag in ('visual', 'collision'):
            element = ET.SubElement(link, tag)
            ET.SubElement(element, 'origin', xyz=f'{_fmt(L / 2)} 0 0', rpy='0 0 0')
            geometry = ET.SubElement(element, 'geometry')
            ET.SubElement(geometry, 'box', size=f'{_fmt(L)} {_fmt(w)} {_fmt(w)}')
    fixed = ET.SubElement(robot, 'joint', name='base_joint', type='fixed')
    ET.SubElement(fixed, 'parent', link='base_link')
    ET.SubElement(fixed, 'child', link='link_1')
    ET.SubElement(fixed, 'origin', xyz='0 0 0', rpy='0 0 0')
    for i, name in enumerate(desc.joint_names, start=1):
        joint = ET.SubElement(robot, 'joint', name=name, type='revolute')
        ET.SubElement(joint, 'parent', link=f'link_{i}')
        ET.SubElement(joint, 'child', link=f'link_{i + 1}')
        ET.SubElement(joint, 'origin', xyz=f'{_fmt(L)} 0 0', rpy='0 0 0')
        ET.SubElement(joint, 'axis', xyz='0 0 1')
        ET.SubElement(joint, 'limit', lower=_fmt(-desc.limits.position),
                      upper=_fmt(desc.limits.position), velocity=_fmt(desc.limits.velocity),
                      effort=_fmt(desc.limits.torque))
    ET.indent(robot)
    header = ('<?xml version="1.0"?>\n'
              '<!-- Generated from snake_description/snake_description/config/snake.yaml by\n'
              '     python -m snake_description.urdf; do not edit by hand. -->\n')
    return header + ET.tostring(robot, encoding='unicode') + '\n'


def main(argv=None) -> int:
    """``python -m snake_description.urdf [OUT]``: write (or print) the URDF."""
    import argparse

    from .description import load_description
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument('out', nargs='?', help='file to write; stdout if omitted')
    args = parser.parse_args(argv)
    text = generate_urdf(load_description())
    if args.out:
        with open(args.out, 'w') as f:
            f.write(text)
    else:
        print(text, end='')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
