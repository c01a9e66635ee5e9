"""The paper's middleware (§4, Table 1): the study over ROS 1, the person's controller on
``/joy`` and the arm behind a topic interface (extra ``ros``; ROS itself from Debian).

Nothing here imports ROS until it is used: the settings (:mod:`.config`), the ``Joy``
decoding (:mod:`.joy`) and the messages' content (:mod:`.messages`) are plain Python, and
:mod:`.node` finds ``rospy`` (in the virtual environment, else Debian's ``dist-packages``)
when a node starts.

- :class:`~shared_autonomy.ros.operator.RosOperator` — the person's presses on ``/joy`` into
  the console's operator, through the same protocol code as the page's buttons (a refusal is
  published on ``/shared_autonomy/feedback``), and every prompt published on
  ``/shared_autonomy/proposal``;
- :class:`~shared_autonomy.ros.backend.RosBackend` — the robot backend: each call publishes
  the target pose (``/shared_autonomy/target_pose``) and the operation
  (``/shared_autonomy/command``), and returns when the arm reports arrival
  (``/shared_autonomy/arrived``), or stops the episode after the timeout;
- :mod:`~shared_autonomy.ros.arm` — ``shared-autonomy ros-arm``: the grid or the MuJoCo Jaco
  behind those topics;
- :mod:`~shared_autonomy.ros.transport` — ``shared-autonomy serve --transport ros``.

Topics (names under :attr:`RosConfig.namespace <shared_autonomy.ros.config.RosConfig>`):

==============================  ==========================  ==================================
topic                           type                        from → to
==============================  ==========================  ==================================
``/joy``                        ``sensor_msgs/Joy``         controller → study
``/shared_autonomy/proposal``   ``std_msgs/String`` (JSON)  study → display
``/shared_autonomy/feedback``   ``std_msgs/String``         study → display / speaker
``/shared_autonomy/target_pose`` ``geometry_msgs/PoseStamped`` study → arm
``/shared_autonomy/command``    ``std_msgs/String`` (JSON)  study → arm
``/shared_autonomy/arrived``    ``std_msgs/String`` (JSON)  arm → study
``/joint_states``               ``sensor_msgs/JointState``  MuJoCo stand-in arm → anyone
==============================  ==========================  ==================================
"""

from shared_autonomy.ros.config import TOPICS, RosConfig
from shared_autonomy.ros.joy import PRESS_ORDER, JoyDecoder

__all__ = ["PRESS_ORDER", "TOPICS", "JoyDecoder", "RosConfig"]
