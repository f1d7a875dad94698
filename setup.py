from glob import glob

from setuptools import find_packages, setup

PACKAGE = "hfv_control"

# Every console script is also installed into lib/hfv_control so that
# `ros2 run hfv_control <name>` finds it on a colcon install.
CONSOLE_SCRIPTS = [
    # the tools
    "hfv-sim = hfv_control.tools.sim:main",
    "hfv-montecarlo = hfv_control.tools.montecarlo:main",
    "hfv-demo = hfv_control.tools.demo:main",
    "hfv-score = hfv_control.tools.score:main",
    "hfv-replay = hfv_control.tools.replay:main",
    "hfv-analyze = hfv_control.tools.analyze:main",
    "hfv-param = hfv_control.tools.param:main",
    # the nodes
    "plant = hfv_control.ros.entry:plant",
    "disturbance_injector = hfv_control.ros.entry:disturbance_injector",
    "observer = hfv_control.ros.entry:observer",
    "controller = hfv_control.ros.entry:controller",
    "recorder = hfv_control.ros.entry:recorder",
]

setup(
    name=PACKAGE,
    version="0.2.0",
    packages=find_packages(include=["hfv_kernels", "hfv_plant", "hfv_plant.*", "hfv_ros",
                                    "hfv_control", "hfv_control.*"]),
    package_data={"hfv_ros": ["fastdds.xml"]},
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
