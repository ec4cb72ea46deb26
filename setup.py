from pathlib import Path

from setuptools import find_packages, setup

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

if __name__ == "__main__":
    setup(
        name=PACKAGE,
        version="0.1.0",
        packages=find_packages(include=["throw_planner", "throw_sim", "throw_cell"]),
        data_files=DATA_FILES,
        install_requires=["setuptools", "numpy", "pyyaml"],
        zip_safe=True,
        maintainer="throw_cell developers",
        maintainer_email="throw-cell@example.com",
        description="Robust throw planning, simulation and Monte-Carlo for a planar 3-DOF arm.",
        license="Apache-2.0",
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
