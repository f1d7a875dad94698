from glob import glob

from setuptools import setup

PACKAGE = "hfv_control"

# Every console script is also installed into lib/hfv_control so that
# `ros2 run hfv_control <name>` finds it on a colcon install.
CONSOLE_SCRIPTS = [
    "hfv-sim = hfv_control.cli:main",
    "sim = hfv_control.cli:main",
    "hfv-montecarlo = hfv_control.montecarlo:main",
    "montecarlo = hfv_control.montecarlo:main",
    "hfv-demo = hfv_control.demo:main",
    "hfv-score = hfv_control.scorer:main",
    "scorer = hfv_control.scorer:main",
    "recorder = hfv_control.recorder_node:main",
    "hfv-replay = hfv_control.player:main",
    "player = hfv_control.player:main",
    "plant = hfv_plant.plant_node:main",
    "disturbance_injector = hfv_plant.disturbance_node:main",
    "observer = hfv_control.observer_node:main",
    "controller = hfv_control.controller_node:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=["hfv_plant", "hfv_control"],
    package_data={"hfv_control": ["fastdds.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="hfv_control developers",
    maintainer_email="hfv-control@example.org",
    description="Hypersonic-vehicle longitudinal simulator with hybrid adaptive NDI control (ROS 2 Jazzy)",
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
