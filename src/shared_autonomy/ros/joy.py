"""Block III over ROS: ``sensor_msgs/Joy`` readings turned into presses of the console's buttons.

``joy`` publishes the whole state of the pad at every change; a *press* is a button going
down (or a D-pad axis going past the threshold) since the previous message. A held button is
one press, however many messages repeat it.

>>> decoder = JoyDecoder(RosConfig())
>>> decoder.presses(buttons=[1, 0, 0, 0], axes=[0.0] * 8)         # A
['Good']
>>> decoder.presses(buttons=[1, 0, 0, 0], axes=[0.0] * 8)         # still held: nothing new
[]
>>> decoder.presses(buttons=[0, 1, 1, 0], axes=[0.0] * 8)         # B and X together
['Override']
>>> decoder.presses(buttons=[0] * 4, axes=[0, 0, 0, 0, 0, 0, 1.0, 0])   # D-pad left
['Left']
>>> decoder.presses(buttons=[0] * 15, axes=[0] * 6 + [0.0, -1.0])  # D-pad down; pad buttons too
['Back']
"""

from __future__ import annotations

from collections.abc import Sequence

from .config import RosConfig

#: The order presses that arrive in one message are taken in, Continue last. B + X together
#: is one Override (which rates the proposal −1 itself), not a Bad that would let it run.
PRESS_ORDER = ("Bad", "Good", "Override", "Left", "Right", "Forward", "Back", "Continue")


class JoyDecoder:
    """Presses of the console's buttons from consecutive ``Joy`` readings.

    Args:
        config: the button and axis indices (:class:`~shared_autonomy.ros.config.RosConfig`).
    """

    def __init__(self, config: RosConfig) -> None:
        self.config = config
        c = config
        self._buttons: dict[str, int] = {
            "Good": c.button_good,
            "Bad": c.button_bad,
            "Override": c.button_override,
            "Continue": c.button_continue,
            **dict(zip(("Left", "Right", "Forward", "Back"), c.dpad_buttons, strict=True)),
        }
        self._down: frozenset[str] = frozenset()

    def held(self, buttons: Sequence[int], axes: Sequence[float]) -> frozenset[str]:
        """The console buttons held down in one reading."""
        down = {name for name, k in self._buttons.items() if k < len(buttons) and buttons[k]}
        threshold = self.config.axis_threshold
        horizontal, vertical = self.config.dpad_axes
        pad = ((horizontal, "Left", "Right"), (vertical, "Forward", "Back"))
        for index, positive, negative in pad:
            value = float(axes[index]) if index < len(axes) else 0.0
            if value >= threshold:
                down.add(positive)
            elif value <= -threshold:
                down.add(negative)
        return frozenset(down)

    def presses(self, buttons: Sequence[int], axes: Sequence[float]) -> list[str]:
        """The buttons that went down since the previous reading, in :data:`PRESS_ORDER`."""
        down = self.held(buttons, axes)
        new = down - self._down
        self._down = down
        if "Override" in new:
            new -= {"Bad"}
        return [name for name in PRESS_ORDER if name in new]

    def reset(self) -> None:
        """Forget what was held (a reconnected pad starts from nothing held)."""
        self._down = frozenset()
