"""Link setup.py's data files into a prefix, for an editable (develop) install.

Editable installs put the Python packages on the path but do not install data files;
ROS tools find the package through them (ament index marker, share/ folder).
"""

import runpy
import sys
from pathlib import Path


def main() -> None:
    root = Path(__file__).resolve().parents[1]
    prefix = Path(sys.argv[1] if len(sys.argv) > 1 else sys.prefix)
    data_files = runpy.run_path(str(root / "setup.py"), run_name="data_files")["DATA_FILES"]
    for folder, files in data_files:
        target = prefix / folder
        target.mkdir(parents=True, exist_ok=True)
        for name in files:
            link = target / Path(name).name
            link.unlink(missing_ok=True)
            link.symlink_to(root / name)


if __name__ == "__main__":
    main()
