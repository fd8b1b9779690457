"""A URDF reduced to the arm's kinematic chain: what the planner loads of another arm's model.

Labs' robot descriptions (what a driver puts on `/robot_description`) name their meshes as
`package://` paths that resolve only inside a ROS workspace, and carry a gripper's finger
joints beside the arm's. Neither matters for kinematics, and pybullet's IK answers for every
movable joint of a model: so the planner loads only the links from the root to the tool link
and the joints between them, with their inertia but without a visual or collision shape.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

Element = ET.Element
_PREFIXED = re.compile(r"""\s(?!xmlns:)[A-Za-z_][\w.-]*:[A-Za-z_][\w.-]*\s*=\s*("[^"]*"|'[^']*')""")


class UrdfError(ValueError):
    """The text is no URDF the chain can be read from (the message says why)."""


def chain(text: str, tool_link: str) -> tuple[str, tuple[str, ...]]:
    """(the URDF of the chain from the root link to `tool_link`, its movable joints in order)."""
    try:
        robot = ET.fromstring(text)
    except ET.ParseError as exc:
        try:  # attributes of a simulator's own, in a namespace never declared (Drake's
            robot = ET.fromstring(_PREFIXED.sub("", text))  # drake:acceleration): ignored,
        except ET.ParseError:  # as pybullet and ROS's urdfdom ignore them
            raise UrdfError(f"the URDF is not well-formed XML ({exc})") from None
    if robot.tag != "robot":
        raise UrdfError(f"the URDF's root element is <{robot.tag}>, not <robot>")
    links = {link.get("name"): link for link in robot.findall("link")}
    if tool_link not in links:
        raise UrdfError(f"the URDF has no link {tool_link!r}")
    parent_joint: dict[str, Element] = {}
    for joint in robot.findall("joint"):
        child = joint.find("child")
        name = None if child is None else child.get("link")
        if name is None or name in parent_joint:
            raise UrdfError(
                f"joint {joint.get('name')!r}: no child link, or a link with two parents"
            )
        parent_joint[name] = joint
    path: list[Element] = []
    link = tool_link
    while link in parent_joint:
        joint = parent_joint[link]
        path.append(joint)
        parent = joint.find("parent")
        link = "" if parent is None else str(parent.get("link"))
        if link not in links or len(path) > len(links):
            raise UrdfError(f"joint {joint.get('name')!r}: its parent link {link!r} is not a link")
    path.reverse()
    out = ET.Element("robot", {"name": robot.get("name", "arm")})
    names = [link] + [str(_child(j)) for j in path]
    for name in names:
        out.append(_bare_link(links[name]))
    movable: list[str] = []
    for joint in path:
        kept = ET.SubElement(out, "joint", dict(joint.attrib))
        for part in joint:
            if part.tag != "mimic":  # a mimicked joint off the chain is not in this model
                kept.append(part)
        if joint.get("type") != "fixed":
            movable.append(str(joint.get("name")))
    return ET.tostring(out, encoding="unicode"), tuple(movable)


def _child(joint: Element) -> str | None:
    child = joint.find("child")
    return None if child is None else child.get("link")


_NO_INERTIA = (  # a link without one (a frame such as tool0): pybullet would warn and take 1 kg
    '<inertial><mass value="0.001"/>'
    '<inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>'
)


def _bare_link(link: Element) -> Element:
    """The link with its inertia only: meshes and shapes are not kinematics."""
    bare = ET.Element("link", {"name": str(link.get("name"))})
    inertial = link.find("inertial")
    bare.append(inertial if inertial is not None else ET.fromstring(_NO_INERTIA))
    return bare
