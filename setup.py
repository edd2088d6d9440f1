"""ament_python package: biped_sim (plant side, bags, analysis) and biped_controller."""
from glob import glob

from setuptools import Extension, find_packages, setup

package_name = "biped_walker"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["biped_sim", "biped_sim.*", "biped_controller"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/msg_configs",
         glob("msg_configs/*.yaml") + glob("msg_configs/*.xml")     # + the Fast DDS profile
         + glob("msg_configs/*.json")),                             # + the Foxglove layout
    ],
    package_data={"biped_sim.app": ["report_template.html"]},
    # the public relay's sending thread (biped_sim/ros/relay.py): C, so that it takes no GIL
    ext_modules=[Extension("biped_sim.ros._relay", ["biped_sim/ros/_relay.c"],
                           extra_compile_args=["-O2", "-Wall"])],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="biped dev",
    maintainer_email="dev@biped.local",
    description="Semi-passive biped under hip torque and heel impulse (Zhou, Jiang & Jiang 2023)",
    license="Apache-2.0",
    tests_require=["pytest"],
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [
            "biped-walk = biped_sim.app.cli.main:entry",
            "biped-sim = biped_sim.ros.simulator_node:main",
            "biped-controller = biped_controller.controller_node:main",
            "biped-record = biped_sim.ros.recorder_node:main",
            "biped-foxglove = biped_sim.ros.foxglove_bridge:main",
        ],
    },
)
