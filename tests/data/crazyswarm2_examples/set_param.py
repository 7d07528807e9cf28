#!/usr/bin/env python

from flight.crazyswarm import Crazyswarm


def main():
    # In case of key errors, wait for all the crazyflies to be fully connected
    # before running the script.
    # Also 'query_all_values_on_connect' should be set to True in the server.yaml file.
    swarm = Crazyswarm()
    timeHelper = swarm.timeHelper
    allcfs = swarm.allcfs

    # disable LED (one by one)
    for cf in allcfs.crazyflies:
        cf.setParam('led.bitmask', 128)
        timeHelper.sleep(1.0)
        if cf.getParam('led.bitmask') != 128:
            print('LED is not disabled!')

    timeHelper.sleep(2.0)

    # enable LED (broadcast)
    allcfs.setParam('led.bitmask', 0)
    timeHelper.sleep(5.0)


if __name__ == '__main__':
    main()
