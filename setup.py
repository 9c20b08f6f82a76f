"""ament_python package: colcon in a ROS workspace, or pip in a plain venv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "wmr_control"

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
    install_requires=["setuptools", "numpy", "numba", "scipy", "PyYAML", "matplotlib"],
    zip_safe=True,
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
            "record = wmr_control.cli.record:main",
            "replay = wmr_control.cli.replay:main",
        ],
    },
)
