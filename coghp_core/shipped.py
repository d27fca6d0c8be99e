"""The pretrained policies shipped with the package, found by name from any folder (no torch, no MuJoCo).

`pip install .` and `colcon build` install policies/<name>/ as share/coghp_ros/policies/<name>/; an
editable install or a source checkout reads the tree's policies/. A name is the OGBench dataset
name without "-v0" (e.g. pointmaze-medium-navigate); the "-v0" form is accepted too.
"""
from __future__ import annotations

from pathlib import Path

from coghp_core.errors import CheckpointError

PACKAGE = "coghp_ros"
META_NAME = "policy.json"  # policy_format.META_NAME (that module imports torch; this one must not)


def policy_roots() -> list[Path]:
    """Where shipped policies may live, first match wins: the installed share directory
    (prefix/share/coghp_ros beside prefix/lib/pythonX/site-packages: pip and colcon both lay it out
    so), the source tree (an editable install: newer than any copy), the ament index's share
    directory (a sourced ROS workspace laid out otherwise)."""
    here = Path(__file__).absolute()  # where it is installed (a symlink install points into the sources)
    roots = [here.parents[4] / "share" / PACKAGE / "policies"] if len(here.parents) > 4 else []
    roots.append(Path(__file__).resolve().parents[1] / "policies")
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            roots.append(Path(get_package_share_directory(PACKAGE)) / "policies")
        except (PackageNotFoundError, ValueError, OSError):  # OSError: no AMENT_PREFIX_PATH (not sourced)
            pass
    except ImportError:
        pass
    return roots


def shipped_policies() -> dict[str, Path]:
    """{name: policy directory} of every shipped policy, sorted by name."""
    found: dict[str, Path] = {}
    for root in policy_roots():
        if root.is_dir():
            for d in root.iterdir():
                if (d / META_NAME).is_file():
                    found.setdefault(d.name, d)
    return dict(sorted(found.items()))


def shipped_or_path(path_or_name: str | Path) -> Path:
    """`path_or_name` as a path where it exists or is not a bare name, else the shipped policy of that
    name (or the path unchanged if there is none)."""
    path = Path(path_or_name).expanduser()
    if path.exists() or len(path.parts) != 1:
        return path
    return shipped_policies().get(path.name.removesuffix("-v0"), path)


def resolve_policy(path_or_name: str | Path) -> Path:
    """The policy directory `path_or_name` means (`shipped_or_path`); one that does not exist is a
    one-line CheckpointError that says so and names what would load."""
    path = shipped_or_path(path_or_name)
    if path.exists():
        return path
    shipped = shipped_policies()
    name = path.name.removesuffix("-v0")
    hint = (f"; the shipped policy of that name loads by its name alone: {name!r}" if name in shipped
            else f"; shipped policies load by name: {', '.join(shipped) or 'none installed'}")
    raise CheckpointError(f"{path_or_name} does not exist: pass a policy directory made by "
                          f"`coghp export RUN --out DIR`{hint}")
