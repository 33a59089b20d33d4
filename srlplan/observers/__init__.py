"""Mount orientation sources (issue 11): where the runtime's gravity reference comes from.

The keep-orientation task (paper, Results "Control Policy Evaluation", Fig. 5) needs the
orientation of the arm's base in a gravity-aligned world frame. In the paper it came from
motion capture; a worn arm needs its own. Every backend gets it the same way: the runtime
asks a :class:`srlplan.observers.base.MountObserver` on every tick (entry-point group
``srlplan.observers``). Built-in sources:

* ``sim-wearer`` (:mod:`.sim_wearer`): the simulated wearer of the ``sim`` backend;
* ``static`` (:mod:`.static`): the plan's mount pose for a standing wearer (explicit only);
* ``board-imu`` (:mod:`.board_imu`): the IMU on the arm's base plate, over the serial link
  (MOUNT_IMU, docs/protocol.md);
* ``udp`` (:mod:`.udp`): an external tracker (motion capture, a phone) streaming JSON
  datagrams.
"""
