"""Launch the tdct suite: ``ros2 launch tdct_ros tdct.launch.py [simulate:=true] [rviz:=true]``.

Arguments:
  simulate     true = every driver runs against its simulator, parameters from
               share/tdct_ros/config/sim.yaml; false (default) = the rig, config/rig.yaml
  params_file  node parameters (default: sim.yaml or rig.yaml as above)
  record       true (default) = start the recorder (MCAP bags in $ROS_HOME/tdct_bags,
               ~/.ros/tdct_bags by default; split into 1 GiB files)
  rviz         true = start RViz2 with share/tdct_ros/rviz/tdct.rviz (predicted and measured
               shape, body and compliance ellipsoid markers, tip target; frame tdct_base)

Like tdct-bringup, it names share/tdct_ros/config/fastdds_startup.xml as the nodes' Fast DDS
profile (a participant announces itself every 0.2 s for its first 6 s: the file says why)
unless the environment names a profile file already.

Ctrl-C stops every node cleanly (exit 0; the recorder finalizes its bag), however many
SIGINT/SIGTERM arrive: tdct_ros/stop_signals.py.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import IfElseSubstitution, LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = "tdct_ros"
NAMESPACE = "tdct"

# The suite, one row per node: (executable, node name, takes the `simulate` parameter, launch
# argument that must be true for it to start, "" = always). A new node is one row here (its
# executable in setup.py's NODES, its parameters in config/sim.yaml and rig.yaml).
NODES = (  # in start order: what the others wait for first (bringup starts them the same way)
    # the simulated rig owns the truth the simulated drivers measure (only when simulating)
    ("sim_rig_node", "sim_rig", False, "simulate"),
    ("tendon_driver_node", "tendon_driver", True, ""),
    ("insertion_driver_node", "insertion_driver", True, ""),
    ("force_sensor_node", "force_sensor", True, ""),
    ("fbgs_node", "fbgs", True, ""),
    ("model_node", "model", False, ""),
    # the tip controller (sends setpoints only while a MoveTip goal or tip/target is active)
    ("tip_controller_node", "tip_controller", False, ""),
    # the stiffness scheduler (mode off until asked: it must not fight other insertion moves)
    ("stiffness_scheduler_node", "stiffness_scheduler", False, ""),
    ("recorder_node", "recorder", False, "record"),
)

# the variables Fast DDS reads its profile file from: 2.x (Jazzy's), 3.x (the same tuple as
# tdct_ros.bringup.PROFILE_FILE_ENVS; this file imports no tdct_ros module)
PROFILE_FILE_ENVS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")

# (name, default, description); every one is "true" or "false" except params_file
SWITCHES = (
    ("simulate", "false", "run every driver against its simulator (config/sim.yaml)"),
    ("record", "true", "start the recorder (MCAP bags in $ROS_HOME/tdct_bags, ~/.ros/tdct_bags)"),
    ("rviz", "false", "start RViz2 with share/tdct_ros/rviz/tdct.rviz"),
)


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    config = os.path.join(share, "config")
    simulate = LaunchConfiguration("simulate")
    params = LaunchConfiguration("params_file")
    arguments = [
        DeclareLaunchArgument(name, default_value=default, description=text,
                              choices=["true", "false"])
        for name, default, text in SWITCHES
    ]
    arguments.append(DeclareLaunchArgument(
        "params_file",
        default_value=IfElseSubstitution(simulate, os.path.join(config, "sim.yaml"),
                                         os.path.join(config, "rig.yaml")),
        description="node parameters (default: config/sim.yaml if simulate, else rig.yaml)"))
    profile = os.path.join(config, "fastdds_startup.xml")
    own_profile = any(os.environ.get(name) for name in PROFILE_FILE_ENVS)
    environment = [] if own_profile or not os.path.isfile(profile) else [
        SetEnvironmentVariable(name, profile) for name in PROFILE_FILE_ENVS]
    nodes = [
        Node(package=PACKAGE, executable=executable, name=name, namespace=NAMESPACE,
             parameters=[params, {"simulate": simulate}] if takes_simulate else [params],
             output="screen",
             condition=IfCondition(LaunchConfiguration(when)) if when else None)
        for executable, name, takes_simulate, when in NODES
    ]
    nodes.append(Node(package="rviz2", executable="rviz2", name="rviz2", output="screen",
                      arguments=["-d", os.path.join(share, "rviz", "tdct.rviz")],
                      condition=IfCondition(LaunchConfiguration("rviz"))))
    return LaunchDescription([*arguments, *environment, *nodes])
