"""Message types Debian does not package, generated at run time with genpy (msg/README.md).

`define()` makes `control_msgs.msg`, `intera_core_msgs.msg`, `franka_gripper.msg` and
`robotiq_2f_gripper_control.msg` importable in this process, as if their packages were installed:
the classes come from the definition text under `msg/`, through genmsg's parser and genpy's code
generator, executed in memory (no files written, nothing put on sys.path), each class when first
asked for. A package that is importable already is left alone. The dependencies (std_msgs/Header,
trajectory_msgs, geometry_msgs, actionlib_msgs) are Debian's own classes: their definitions are
read back from the classes themselves.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
from pathlib import Path
from types import ModuleType
from typing import Any

from opto_cli.robot.ros import require_rospy

MSG_DIR = Path(__file__).resolve().parent / "msg"
PACKAGES = ("control_msgs", "intera_core_msgs", "franka_gripper", "robotiq_2f_gripper_control")
_SEPARATOR = "\n" + "=" * 80 + "\n"
_lock = threading.RLock()  # a class generated may ask for another


def action_messages(name: str, text: str) -> dict[str, str]:
    """The seven messages an .action file stands for (as genmsg's genaction makes them)."""
    parts = text.split("\n---\n")
    if len(parts) != 3:
        raise ValueError(f"{name}.action: expected goal, result and feedback separated by ---")
    goal, result, feedback = parts
    return {
        f"{name}Goal": goal,
        f"{name}Result": result,
        f"{name}Feedback": feedback,
        f"{name}ActionGoal": f"Header header\nactionlib_msgs/GoalID goal_id\n{name}Goal goal\n",
        f"{name}ActionResult": (
            f"Header header\nactionlib_msgs/GoalStatus status\n{name}Result result\n"
        ),
        f"{name}ActionFeedback": (
            f"Header header\nactionlib_msgs/GoalStatus status\n{name}Feedback feedback\n"
        ),
        f"{name}Action": (
            f"{name}ActionGoal action_goal\n{name}ActionResult action_result\n"
            f"{name}ActionFeedback action_feedback\n"
        ),
    }


def definitions(package: str) -> dict[str, str]:
    """Message name -> definition text for one of PACKAGES."""
    out: dict[str, str] = {}
    for path in sorted((MSG_DIR / package).iterdir()):
        text = path.read_text(encoding="utf-8")
        if path.suffix == ".msg":
            out[path.stem] = text
        elif path.suffix == ".action":
            out.update(action_messages(path.stem, text))
    return out


def _register_installed(context: Any, type_name: str, loaded: set[str]) -> None:
    """Register an installed message type (and what it contains) from its own full text."""
    import genmsg.msg_loader
    import roslib.message

    if type_name in loaded:
        return
    cls = roslib.message.get_message_class(type_name)
    if cls is None:
        raise RuntimeError(f"ROS message type {type_name} is not installed")
    chunks = cls._full_text.split(_SEPARATOR)
    sections = [(type_name, chunks[0])]
    for chunk in chunks[1:]:
        head, _, body = chunk.partition("\n")
        sections.append((head.removeprefix("MSG: ").strip(), body))
    for name, body in reversed(sections):  # contained types first
        if name not in loaded:
            spec = genmsg.msg_loader.load_msg_from_string(context, body, name)
            context.register(name, spec)
            loaded.add(name)


def _external_types(specs: dict[str, Any], own: set[str]) -> set[str]:
    import genmsg.msgs

    found: set[str] = set()
    for spec in specs.values():
        for field_type in spec.types:
            base = genmsg.msgs.bare_msg_type(field_type)
            if genmsg.msgs.is_builtin(base):
                continue
            resolved = genmsg.msgs.resolve_type(base, spec.package)
            if resolved not in own:
                found.add(resolved)
    return found


class _Package:
    """One of PACKAGES as `package.msg`, each class generated when it is first asked for (the
    module's `__getattr__`): a process uses a few of the package's messages, and genpy's
    generating and compiling all of them was 40% of the bridge's start-up CPU."""

    def __init__(self, package: str) -> None:
        self.package = package
        self.texts = definitions(package)
        self.context: Any = None
        self.specs: dict[str, Any] = {}
        top = ModuleType(package)
        top.__path__ = []
        msg = self.msg = ModuleType(f"{package}.msg")
        msg.__path__ = []
        msg.__getattr__ = self._class  # type: ignore[method-assign]
        msg.__dir__ = lambda: sorted(self.texts)  # type: ignore[method-assign]
        top.msg = msg  # type: ignore[attr-defined]
        sys.modules[package] = top
        sys.modules[f"{package}.msg"] = msg

    def _parse(self) -> None:
        """The package's definitions and the installed types they contain, in genmsg's context."""
        import genmsg.msg_loader

        package, context = self.package, genmsg.msg_loader.MsgContext.create_default()
        own = {f"{package}/{name}" for name in self.texts}
        specs = {
            f"{package}/{name}": genmsg.msg_loader.load_msg_from_string(
                context, text, f"{package}/{name}"
            )
            for name, text in self.texts.items()
        }
        loaded: set[str] = set()
        for external in sorted(_external_types(specs, own)):
            _register_installed(context, external, loaded)
        for name, spec in specs.items():
            context.register(name, spec)
        self.context, self.specs = context, specs

    def _class(self, short: str) -> Any:
        """The message class `short`, generated now (once: it is then the module's attribute)."""
        if short not in self.texts:
            raise AttributeError(f"module {self.msg.__name__!r} has no attribute {short!r}")
        import genpy.generator

        with _lock:
            if short in self.msg.__dict__:  # another thread generated it meanwhile
                return self.msg.__dict__[short]
            if self.context is None:
                self._parse()
            full_name = f"{self.package}/{short}"
            spec = self.specs[full_name]
            code = "\n".join(genpy.generator.msg_generator(self.context, spec, {}))
            module = ModuleType(f"{self.package}.msg._{short}")
            exec(
                compile(code, f"<{full_name}, generated by opto from msg/>", "exec"),
                module.__dict__,
            )
            sys.modules[module.__name__] = module
            cls = getattr(module, short)
            setattr(self.msg, short, cls)
            return cls


def define() -> None:
    """Make the PACKAGES' messages importable (once per process)."""
    require_rospy()
    with _lock:
        for package in PACKAGES:
            if package in sys.modules:
                continue
            if importlib.util.find_spec(package) is not None:
                continue  # a real install: use it
            _Package(package)
