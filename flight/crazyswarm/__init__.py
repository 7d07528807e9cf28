"""Crazyswarm2's Python API (``crazyflie_py``) without ROS, on the project's transports.

A Crazyswarm2 script runs with its imports changed from ``crazyflie_py`` to
``flight.crazyswarm``::

    from flight.crazyswarm import Crazyswarm
    from flight.crazyswarm.uav_trajectory import Trajectory

    swarm = Crazyswarm()            # TRANSFORMARS_CRAZYFLIES names the crazyflies.yaml
    cf = swarm.allcfs.crazyflies[0]
    cf.takeoff(targetHeight=1.0, duration=2.5)
    swarm.timeHelper.sleep(3.0)
    cf.land(targetHeight=0.04, duration=2.5)
    swarm.timeHelper.sleep(3.0)

``transformars run SCRIPT.py --crazyflies FILE [--backend sim|cflib|mavlink] [--lockstep]
[--log LOG.csv]`` sets the environment and runs the script (docs/crazyswarm.md).
"""

from flight.crazyswarm.crazyflie import Crazyflie, CrazyflieServer, TimeHelper
from flight.crazyswarm.swarm import Crazyswarm, Input, Settings, settings_from_env

__all__ = ["Crazyswarm", "Crazyflie", "CrazyflieServer", "TimeHelper", "Input", "Settings",
           "settings_from_env"]
