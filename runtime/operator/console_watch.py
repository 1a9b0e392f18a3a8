"""`watch [module]`: the status block redrawn in place until a key is pressed.

The terminal goes to cbreak mode (keys one by one, not echoed; Ctrl-C still
interrupts) for as long as the block is shown, and back to what it was
whatever happens; the last block stays on the screen and the prompt returns.
"""

from __future__ import annotations

import os
import select
import termios
import tty

from runtime.core.errors import RefusedCommand
from runtime.operator.commands import status_lines
from runtime.operator.console_screen import Screen
from runtime.session.session import Session

REDRAW_S = 0.5


def watch(screen: Screen, session: Session, module: str | None, fd: int) -> str:
    """Redraw until a key (the key is read, not passed on); returns the closing line."""
    if not os.isatty(fd) or not screen.tty:
        raise RefusedCommand("watch needs a terminal; status prints the block once")
    what = module or "the robot"
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)
    screen.out.write("\x1b[?25l")  # no cursor blinking in the block
    try:
        while True:
            lines = status_lines(session, module)
            screen.show_block([f"watching {what}: t = {session.loop.t_s:.2f} s "
                               "(press any key to stop)", *lines])
            ready, _, _ = select.select([fd], [], [], REDRAW_S)
            if ready:
                os.read(fd, 64)
                return f"stopped watching {what}"
    finally:
        screen.end_block()
        screen.out.write("\x1b[?25h")
        screen.out.flush()
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
