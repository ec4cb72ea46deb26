import os
import subprocess
import sys
from pathlib import Path
from typing import ClassVar

from setuptools import Command, find_packages, setup
from setuptools.command.install import install

PACKAGE = "throw_cell"
HERE = Path(__file__).resolve().parent

# Also linked into the prefix by tools/link_data_files.py for editable installs,
# which do not install data files (as colcon's --symlink-install does).
DATA_FILES = [
    ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
    (f"share/{PACKAGE}", ["package.xml"]),
    (f"share/{PACKAGE}/config",
     [str(path.relative_to(HERE)) for path in sorted(HERE.glob("config/*.*ml"))]),
    (f"share/{PACKAGE}/launch",
     [str(path.relative_to(HERE)) for path in sorted(HERE.glob("launch/*.launch.py"))]),
]

# numba kernels, compiled into their package's __pycache__ (20-45 s cold); a process
# that finds them there loads them in about a second.
KERNELS = ("throw_sim.kernel", "throw_planner.sensitivity.kernel", "throw_planner.motion.kernel")


def compile_kernels(package_dir: str) -> None:
    """Compile every kernel of the packages in package_dir, side by side, from scratch:
    numba checks a cached kernel against its own file only, not against the functions
    it inlines from throw_planner/model/compiled.py."""
    for module in KERNELS:
        package, name = module.rsplit(".", 1)
        for cached in Path(package_dir, *package.split("."), "__pycache__").glob(
                f"{name}.*.nb[ic]"):
            cached.unlink()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [package_dir, os.environ.get("PYTHONPATH")])))
    compiling = [subprocess.Popen([sys.executable, "-m", module], env=env, cwd=package_dir)
                 for module in KERNELS]
    failed = [module for module, process in zip(KERNELS, compiling, strict=True)
              if process.wait() != 0]
    if failed:
        raise RuntimeError(f"compiling the numba kernels of {', '.join(failed)} failed")


class CompileKernels(Command):
    """`setup.py compile_kernels`: compile the kernels of the source tree (make setup)."""

    description = "compile the numba kernels into the source tree's cache"
    user_options: ClassVar[list] = []  # distutils wants a list

    def initialize_options(self) -> None:
        pass

    def finalize_options(self) -> None:
        pass

    def run(self) -> None:
        compile_kernels(str(HERE))


class InstallWithKernels(install):
    """An install (colcon build) also compiles the installed kernels, so that a node's
    first plan does not wait for numba."""

    def run(self) -> None:
        super().run()
        compile_kernels(self.install_lib)


if __name__ == "__main__":
    setup(
        name=PACKAGE,
        version="0.1.0",
        packages=find_packages(include=["throw_planner", "throw_planner.*", "throw_sim",
                                         "throw_cell"]),
        data_files=DATA_FILES,
        install_requires=["setuptools", "numpy", "pyyaml"],
        zip_safe=True,
        maintainer="throw_cell developers",
        maintainer_email="throw-cell@example.com",
        description="Robust throw planning, simulation and Monte-Carlo for a planar 3-DOF arm.",
        license="Apache-2.0",
        cmdclass={"compile_kernels": CompileKernels, "install": InstallWithKernels},
        entry_points={
            "console_scripts": [
                "throw-cell = throw_cell.cli:main",
                "planner_node = throw_cell.planner_node:main",
                "simulator_node = throw_cell.simulator_node:main",
                "monte_carlo_node = throw_cell.monte_carlo_node:main",
                "recorder_node = throw_cell.recorder_node:main",
            ],
        },
    )
