"""ament_python package railmr_bringup (also installs with ``pip install -e``)."""
import glob

from setuptools import find_packages, setup

PACKAGE = "railmr_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    description='railmr bring-up: CLI, launcher, in-process engine, MCAP recorder, replay and report.',
    packages=find_packages(exclude=["test", "tests"]),
    package_data={PACKAGE: ["data/*", "config/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob.glob("config/*.yaml")),
    ],
    install_requires=['mcap', 'matplotlib', 'tqdm'],
    zip_safe=True,
    entry_points={
        "console_scripts": ['railmr = railmr_bringup.cli:main',
                            'railmr_graph_composed = railmr_bringup.launcher:composed_main',
                            'railmr_recorder = railmr_bringup.recorder_node:main'],
    },
)
