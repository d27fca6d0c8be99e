"""ROS parameter descriptors with descriptions and ranges, and the start-up chores shared by the
package's nodes (`--help`, unknown parameter names, stop signals)."""
from __future__ import annotations

import signal
import sys
from typing import Iterable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


def descriptor(description: str, type_: int, *, read_only: bool = True, constraints: str = "",
               float_range: tuple[float, float] | None = None,
               int_range: tuple[int, int] | None = None) -> ParameterDescriptor:
    d = ParameterDescriptor(description=description, type=type_, read_only=read_only,
                            additional_constraints=constraints)
    if float_range:
        d.floating_point_range = [FloatingPointRange(from_value=float_range[0], to_value=float_range[1])]
    if int_range:
        d.integer_range = [IntegerRange(from_value=int_range[0], to_value=int_range[1], step=1)]
    return d


# Declared by rclpy itself on every node.
BUILTIN_PARAMETERS = ("use_sim_time",)


def unknown_overrides(node: Node, known: Iterable[str]) -> list[str]:
    """Names given with `-p` or a params file that `node` does not declare (rclpy ignores them silently)."""
    names = set(known) | set(BUILTIN_PARAMETERS)
    given = getattr(node, "_parameter_overrides", {})  # rclpy keeps no public list of the overrides
    return sorted(n for n in given if n not in names and not n.startswith("qos_overrides."))


def start_rclpy(executable: str, doc: str, topics: Sequence[tuple[str, str, str]],
                parameters: dict[str, tuple[object, ParameterDescriptor]], args: list[str] | None) -> int | None:
    """A node executable's start: `--help` (printed from the module docstring's first paragraph, "name: summary")
    or `rclpy.init`. The exit code when the node is not to run (0 after the help, 2 after one line on a malformed
    command line), None once rclpy is initialised."""
    if _wants_help(sys.argv if args is None else args):
        print(_usage(executable, doc.split("\n\n")[0].split(": ", 1)[1], topics, parameters))
        return 0
    try:
        # The nodes handle signals themselves (StopSignals): the stop action still goes out on Ctrl-C / SIGTERM, a
        # signal while a policy loads ends the process without a traceback, and rclpy's own handler would shut
        # the context down under a running spin_once (an RCLError, exit 1, instead of a clean end).
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rcl raises a private RCLError for a malformed --ros-args
        print(_init_error(executable, exc), file=sys.stderr)
        return 2
    return None


def _wants_help(argv: Sequence[str]) -> bool:
    """`-h` / `--help` among the program's own arguments (outside `--ros-args ... [--]`)."""
    in_ros = False
    for a in argv[1:]:
        if a in ("--ros-args", "--"):
            in_ros = a == "--ros-args"
        elif not in_ros and a in ("-h", "--help"):
            return True
    return False


def _init_error(node_name: str, exc: Exception) -> str:
    """One line for a malformed command line (rcl's message runs on with its parser's internals)."""
    text = str(exc).splitlines()[0].split(". Error:")[0]
    return f"{node_name}: error: {text}; arguments are --ros-args -p NAME:=VALUE (see {node_name} --help)"


def _usage(executable: str, summary: str, topics: Sequence[tuple[str, str, str]],
           parameters: dict[str, tuple[object, ParameterDescriptor]]) -> str:
    """`--help` text: how to start the node, its topics (direction, name, type) and parameters."""
    lines = [f"usage: ros2 run coghp_ros {executable} [--ros-args -p NAME:=VALUE ... "
             "--params-file FILE -r __ns:=/NAMESPACE -r FROM:=TO]", "", summary, "", "topics (relative names "
             "follow the node's namespace):"]
    lines += [f"  {d:5} {name:28} {type_}" for d, name, type_ in topics]
    lines += ["", "parameters (name, default: description):"]
    for name, (default, desc) in parameters.items():
        rw = "" if desc.read_only else " [settable at run time]"
        lines.append(f"  {name} = {default!r}: {desc.description}{rw}")
    lines += ["  use_sim_time = False: follow /clock (rclpy's own parameter)", ""]
    return "\n".join(lines)


class StopSignals:
    """SIGINT and SIGTERM, once: before `spinning()` they raise KeyboardInterrupt wherever the program is
    (e.g. loading a policy), so start-up ends cleanly; while spinning they only set `requested`, which
    the spin loop checks (an exception raised inside an executor's callback would be logged as fatal
    and swallowed). Later signals are ignored, so cleanup (a stop action, closing a recording) runs
    unbroken. For use with `rclpy.init(signal_handler_options=SignalHandlerOptions.NO)`."""

    def __init__(self) -> None:
        self.requested = False
        self._raise = True
        signal.signal(signal.SIGINT, self._handle)
        signal.signal(signal.SIGTERM, self._handle)

    def spinning(self) -> None:
        self._raise = False

    def _handle(self, signum, frame) -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        self.requested = True
        if self._raise:
            raise KeyboardInterrupt
