"""The operator console (Block IV on a screen): a real person runs the study in a browser.

``shared-autonomy serve`` starts a local web app (FastAPI + WebSocket) whose page shows the
autonomy-to-human channel (the polar cells, the proposed action, the prior and posterior
bars when SHFT is active) and carries the controller of the paper's Figure 5c: ``Override``,
``Good``, ``Bad``, ``Left``, ``Right``, ``Forward``, ``Back``, plus ``Continue`` (no input).

- :class:`WebOperator` — the :class:`~shared_autonomy.operators.Operator` whose answers come
  from the page, validated against the open prompt (:mod:`.web_operator`; the records and
  JSON the page is shown are made in :mod:`.page_state`);
- :func:`create_app` — the web app (:mod:`.app`), put together from :mod:`.security`
  (:class:`ConsoleConfig`, the token, Host and Origin checks in one ``authorize``, the rate
  limit), :mod:`.hub` (the sockets, who holds control, the socket protocol) and
  :mod:`.routes` (the page, the state API, the report, the WebSocket);
- :class:`ConsoleServer` — uvicorn on a bound socket (:mod:`.server`);
- :func:`build_console` — the person's runs, operator and server in one (:mod:`.launch`);
- :mod:`.protocol` — the message schema and the buttons' gating per experiment (Table 2).

How a participant answers (the page says the same):

=================  ==========================================================  =============
moment             buttons                                                     keys
=================  ==========================================================  =============
plan start         a direction (a hint the robot plans with), or ``Continue``  arrows / WASD,
(EXP-4, EXP-5)                                                                 Space
proposal           one press each: ``Good`` rates it +1 and ``Bad`` −1, and    G, B, O,
                   it runs; ``Override`` rejects it (rated −1 where the        Space
                   experiment takes ratings); ``Continue`` lets it run unrated
after an override  a direction (the robot takes it), or ``Continue`` for the   arrows / WASD,
(EXP-3 onward)     robot's next best action                                    Space
=================  ==========================================================  =============

Gamepad (browser Gamepad API, standard mapping): D-pad up/down/left/right = Forward / Back /
Left / Right; button 0 (A, ✕) = Good; 1 (B, ○) = Bad; 2 (X, □) = Override; 3 (Y, △) and 9
(Start) = Continue.
"""

from shared_autonomy.console.app import create_app
from shared_autonomy.console.launch import Console, build_console
from shared_autonomy.console.protocol import BUTTONS, ButtonState, button_states, parse_message
from shared_autonomy.console.security import ConsoleConfig, TokenBucket
from shared_autonomy.console.server import ConsoleServer
from shared_autonomy.console.web_operator import ConsoleClosed, Counters, RunInfo, WebOperator
from shared_autonomy.console.worker import ParticipantWorker

__all__ = [
    "BUTTONS",
    "ButtonState",
    "Console",
    "ConsoleClosed",
    "ConsoleConfig",
    "ConsoleServer",
    "Counters",
    "ParticipantWorker",
    "RunInfo",
    "TokenBucket",
    "WebOperator",
    "build_console",
    "button_states",
    "create_app",
    "parse_message",
]
