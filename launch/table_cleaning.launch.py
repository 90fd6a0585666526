"""`ros2 launch crog_ros table_cleaning.launch.py`: the table-cleaning system, full ROS 2 install.

Starts the same three nodes with the same parameters as `ros2 run crog_ros table_cleaning` (both
read crog_ros.demo.params): `arm` owns the clock (publishes /clock, use_sim_time false),
`perception` and `grasp_executor` run on simulated time. Then, in a second terminal with the
same ROS_DOMAIN_ID, drive it with

    ros2 run crog_ros table_cleaning --attach                 # the scored benchmark
    ros2 run crog_ros table_cleaning --attach --interactive   # type instructions

or publish on /instruction yourself (`ros2 topic pub --once /instruction std_msgs/String ...`).

Arguments: real_time_factor (simulated seconds per wall second, 0 = as fast as possible),
checkpoint (CROG checkpoint; empty = the shipped default model).
"""
# ruff sees the repository's launch/ folder as the `launch` package, hence the noqa.
from launch import LaunchDescription  # noqa: I001
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from crog_ros.demo.params import DEFAULT_REAL_TIME_FACTOR, node_parameters

NODES = ("arm", "perception", "grasp_executor")


def generate_launch_description():
    params = node_parameters()
    params["arm"]["real_time_factor"] = ParameterValue(LaunchConfiguration("real_time_factor"),
                                                       value_type=float)
    params["perception"]["checkpoint"] = ParameterValue(LaunchConfiguration("checkpoint"),
                                                        value_type=str)
    return LaunchDescription([
        DeclareLaunchArgument("real_time_factor", default_value=str(DEFAULT_REAL_TIME_FACTOR),
                              description="simulated seconds per wall second; 0 = as fast as "
                                          "possible"),
        DeclareLaunchArgument("checkpoint", default_value="",
                              description="CROG checkpoint; empty = the shipped default model"),
        *[Node(package="crog_ros", executable=name, name=name, output="screen",
               parameters=[params[name]]) for name in NODES],
    ])
