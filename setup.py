"""ament_python package: colcon in a ROS workspace, or pip in a plain venv."""

import os
import subprocess
import sys
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "wmr_control"


def warm_cache(where: str) -> None:
    """Compile the blocks into numba's cache beside the installed sources (``colcon build``):
    the first ``ros2 run wmr_control sim_plant`` then loads them instead of compiling for ~10 s
    (a Ctrl-C waited for that compile, and ``ros2 run``'s kill grace cut it). Where numba is
    not importable yet, the first run compiles, as before."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([where, os.environ.get("PYTHONPATH", "")])}
    # run in `where`: `python -m` puts the working directory first (colcon runs setup.py in the
    # source folder, whose package would be compiled instead of the installed one)
    done = subprocess.run([sys.executable, "-m", f"{PACKAGE}.sim.warm"], env=env, cwd=where,
                          check=False)
    if done.returncode:
        print(f"{PACKAGE}: the blocks were not compiled at install (the first run will)",
              file=sys.stderr)


def commands() -> dict[str, type]:
    """``install`` and ``develop`` that warm the cache after they ran (none where setuptools
    is a stand-in: tools/ament_register.py reads setup()'s arguments only)."""
    try:
        from setuptools.command.develop import develop
        from setuptools.command.install import install
    except ImportError:
        return {}

    class InstallAndWarm(install):
        def run(self) -> None:
            super().run()
            if self.root is None:  # an install in place, not a wheel's staging directory
                warm_cache(self.install_lib)

    class DevelopAndWarm(develop):  # colcon build --symlink-install
        def run(self) -> None:
            super().run()
            warm_cache(os.path.dirname(os.path.abspath(__file__)))

    return {"install": InstallAndWarm, "develop": DevelopAndWarm}


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
    ],
    # Every runtime import but rclpy and the ROS message packages (those are package.xml's);
    # numba bounded where its caching and eager compilation were checked (base/jit.py).
    install_requires=["numpy", "numba>=0.60,<0.69", "scipy", "PyYAML", "matplotlib", "rosbags",
                      "tqdm", "foxglove-sdk"],
    extras_require={"dask": ["dask", "distributed"]},  # wmr sweep/tune --dask
    zip_safe=False,  # numba caches machine code beside the sources
    cmdclass=commands(),
    maintainer="wmr_control maintainers",
    maintainer_email="wmr-control@example.com",
    description="FBL Follow-the-Carrot + PID trajectory tracking for a differential-drive WMR",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "wmr = wmr_control.cli.entry:main",
            "sim_plant = wmr_control.cli.entry:sim_plant",
            "carrot = wmr_control.cli.entry:carrot",
            "fbl_controller = wmr_control.cli.entry:fbl_controller",
            "pid_controller = wmr_control.cli.entry:pid_controller",
            "markers = wmr_control.cli.entry:markers",
            "diff_drive = wmr_control.cli.entry:diff_drive",
            "foxglove_bridge = wmr_control.cli.entry:foxglove_bridge",
            "record = wmr_control.cli.entry:record",
            "replay = wmr_control.cli.entry:replay",
            "sim_plant_managed = wmr_control.cli.entry:sim_plant_managed",
            "carrot_managed = wmr_control.cli.entry:carrot_managed",
            "fbl_controller_managed = wmr_control.cli.entry:fbl_controller_managed",
            "pid_controller_managed = wmr_control.cli.entry:pid_controller_managed",
            "diff_drive_managed = wmr_control.cli.entry:diff_drive_managed",
        ],
    },
)
