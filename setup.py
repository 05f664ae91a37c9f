"""ament_python build of mobmanip_ros: executables go to lib/mobmanip_ros for ``ros2 run``."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "mobmanip_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.yaml")),
    ],
    install_requires=["setuptools"],
    # The offline tools' cluster backend (tune/experiments --scheduler); no node imports it.
    extras_require={"cluster": ["dask[distributed]>=2024.8,<2027"]},
    zip_safe=True,
    maintainer="mobmanip_ros developers",
    maintainer_email="mobmanip@example.com",
    description="Null-space task arbitration and hybrid torque control of a mecanum mobile manipulator",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "fake_hardware = mobmanip_ros.nodes.fake_hardware:main",
            "wheel_odometry = mobmanip_ros.nodes.wheel_odometry:main",
            "arm_joint_state = mobmanip_ros.nodes.arm_joint_state:main",
            "mobmanip_sim = mobmanip_ros.nodes.sim:main",
            "mobmanip_export_urdf = mobmanip_ros.tools.export_urdf:main",
            "mobmanip_bench_hardware = mobmanip_ros.tools.bench_hardware:main",
            "mobmanip_mission = mobmanip_ros.tools.mission:main",
            "bag_recorder = mobmanip_ros.nodes.bag_recorder:main",
            "mobmanip_bag_recover = mobmanip_ros.tools.bag_recover:main",
            "excitation_player = mobmanip_ros.nodes.excitation_player:main",
            "mobmanip_excite = mobmanip_ros.tools.excite:main",
            "mobmanip_identify = mobmanip_ros.tools.identify:main",
            "mobmanip_bench_control = mobmanip_ros.tools.bench_control:main",
            "mobmanip_bench_identification = mobmanip_ros.tools.bench_identification:main",
            "task_arbitration = mobmanip_ros.nodes.task_arbitration:main",
            "hybrid_controller = mobmanip_ros.nodes.hybrid_controller:main",
            "platform_guard = mobmanip_ros.nodes.platform_guard:main",
            "mobmanip_experiments = mobmanip_ros.tools.experiments:main",
            "mobmanip_tune = mobmanip_ros.tools.tune:main",
            "mobmanip_bench_experiments = mobmanip_ros.tools.bench_experiments:main",
            "mobmanip_bench_cluster = mobmanip_ros.tools.bench_cluster:main",
            "mobmanip_bench_transport = mobmanip_ros.tools.bench_transport:main",
            "mobmanip_bench_realtime = mobmanip_ros.tools.bench_realtime:main",
            "mobmanip_bench_stall = mobmanip_ros.tools.bench_stall:main",
            "mobmanip_bench_discovery = mobmanip_ros.tools.bench_discovery:main",
            "mobmanip_profile_stack = mobmanip_ros.tools.profile_stack:main",
            "mobmanip_activate = mobmanip_ros.tools.activate:main",
        ],
        "can.interface": ["unix = mobmanip_ros.hardware.unix_can:UnixCanBus"],
    },
)
