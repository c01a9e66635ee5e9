"""Block I over ROS: the person's controller on ``/joy``, answering through the console's operator.

:class:`RosOperator` subscribes to ``sensor_msgs/Joy``, decodes the presses
(:class:`~shared_autonomy.ros.joy.JoyDecoder`) and hands each to
:meth:`WebOperator.press <shared_autonomy.console.WebOperator.press>` — the same gating and
composition as the page's buttons, so a press outside the windows the experiment allows is
refused exactly as in the console. A refusal's reason, and the instruction after Bad, go out
on ``/shared_autonomy/feedback`` (``std_msgs/String``) for a small display or a speaker node.
Every change of the console's state is published on ``/shared_autonomy/proposal``
(:func:`~shared_autonomy.ros.messages.proposal_text`: the open prompt, the proposed action,
π0's prior and, when SHFT is live, the posterior).

The page keeps working beside it (the questionnaire is answered there); both answer the
same open prompt, and whichever answers first is taken.
"""

from __future__ import annotations

import threading
from typing import Any

from shared_autonomy.console.web_operator import Snapshot, WebOperator

from .config import RosConfig
from .joy import JoyDecoder
from .messages import proposal_text
from .node import init_node, load_rospy


class RosOperator:
    """The ``/joy`` controller and the display topics of one console operator.

    Args:
        operator: the console's operator (the Operator the study runner calls).
        config: button mapping and topics.
        node: the ROS node name to join as, if this process has not joined yet.
    """

    def __init__(
        self,
        operator: WebOperator,
        config: RosConfig | None = None,
        node: str = "shared_autonomy_study",
    ) -> None:
        self.operator = operator
        self.config = config or RosConfig()
        self.decoder = JoyDecoder(self.config)
        rospy = load_rospy()
        init_node(node)
        from sensor_msgs.msg import Joy
        from std_msgs.msg import String

        self._text = String
        c = self.config
        self._feedback = rospy.Publisher(c.topic("feedback"), String, queue_size=50)
        self._proposal = rospy.Publisher(
            c.topic("proposal"), String, queue_size=50, latch=True, tcp_nodelay=True
        )
        self._lock = threading.Lock()
        self._closed = False
        self.refusals: list[str] = []
        """Every refusal published, in order (what the person was told)."""
        operator.subscribe(self._on_snapshot)
        self._on_snapshot(operator.snapshot())
        self._joy = rospy.Subscriber(
            c.joy_topic, Joy, self._on_joy, queue_size=100, tcp_nodelay=True
        )

    def _on_joy(self, message: Any) -> None:
        with self._lock:  # one reading at a time, in arrival order
            for name in self.decoder.presses(message.buttons, message.axes):
                self.press(name)

    def press(self, name: str) -> str | None:
        """One press of the console button ``name``; the refusal reason (also published on
        the feedback topic), or ``None``."""
        reason = self.operator.press(name)
        if reason is not None:
            self.refusals.append(reason)
            self.say(f"{name} refused: {reason}")
        return reason

    def say(self, text: str) -> None:
        """Publish ``text`` on the feedback topic."""
        if not self._closed:
            self._feedback.publish(self._text(data=text))

    def _on_snapshot(self, snapshot: Snapshot) -> None:
        # Called under the operator's lock: publishing only queues the message.
        if not self._closed:
            self._proposal.publish(self._text(data=proposal_text(snapshot)))

    def close(self) -> None:
        """Stop listening to the controller and leave the display topics."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._joy.unregister()
        self._proposal.unregister()
        self._feedback.unregister()
