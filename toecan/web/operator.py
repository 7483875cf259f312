"""The technician on the web page as an ``Operator``: a Done and a Cancel button per prompt.

``WebOperator`` implements the same interface as ``TerminalOperator`` and
the lift controller (``toecan.master.operator.Operator`` and its optional
``offer_retry``), so the procedure does not know who answers. ``perform``
puts the instruction on the page (``LiveFeed.set_prompt``) and waits for
the page's answer: Done returns, Cancel raises ``ProcedureAborted`` with the
terminal's words ("aborted by the technician"). ``offer_retry`` asks the
same way: Redo is True, Cancel False.

``hands``: with simulated sensors nobody turns them, so another operator
(``SimOperator``) carries the instruction out once Done is pressed; Done
then means "do it". With real sensors there are no hands: Done means "it
is done".

Answers come from the web server's thread (``answer``); an answer to a
prompt that is no longer open is refused (False), so a second click or a
stale page changes nothing.
"""

from __future__ import annotations

import itertools
import threading
from typing import Any

from toecan.master import Instruction, Operator, ProcedureAborted
from toecan.master.errors import ProcedureError

from .feed import LiveFeed

__all__ = ["WebOperator", "ANSWERS"]

ANSWERS = ("done", "cancel")


class _Prompt:
    def __init__(self, pid: int, view: dict[str, Any]) -> None:
        self.id = pid
        self.view = view
        self.answer: str | None = None
        self.answered = threading.Event()


class WebOperator:
    """See the module docstring. ``feed``: where prompts go; ``hands``: who moves simulated sensors."""

    def __init__(self, feed: LiveFeed, hands: Operator | None = None) -> None:
        self.feed = feed
        self.hands = hands
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._open: _Prompt | None = None
        self._closed = False
        self.performed: list[Instruction] = []

    # -- the procedure's side (its thread) ------------------------------------------------------

    def _ask(self, kind: str, text: str, done_label: str, detail: str = "", **extra: Any) -> str:
        with self._lock:
            if self._closed:
                raise ProcedureAborted("the web page's server stopped", hint="run the procedure again")
            prompt = _Prompt(next(self._ids), {})
            prompt.view = {"id": prompt.id, "kind": kind, "text": text, "detail": detail,
                           "done_label": done_label, "cancel_label": "Cancel", **extra}
            self._open = prompt
        self.feed.set_prompt(prompt.view)
        try:
            prompt.answered.wait()
        finally:
            with self._lock:
                if self._open is prompt:
                    self._open = None
            self.feed.set_prompt(None)
        assert prompt.answer is not None
        return prompt.answer

    def perform(self, instruction: Instruction) -> None:
        """The instruction on the page; Done returns (after ``hands`` did it), Cancel aborts the procedure."""
        answer = self._ask("perform", f"{instruction.text}.", "Done", step=instruction.step,
                           action=instruction.action.value, wheels=list(instruction.wheels))
        if answer == "closed":
            raise ProcedureAborted("the web page's server stopped", hint="run the procedure again")
        if answer != "done":
            raise ProcedureAborted("aborted by the technician")
        if self.hands is not None:
            self.hands.perform(instruction)
        self.performed.append(instruction)

    def inform(self, message: str) -> None:
        """Progress reaches the page as the master's progress events; nothing more to do."""
        if self.hands is not None:
            self.hands.inform(message)

    def offer_retry(self, error: ProcedureError, what: str) -> bool:
        """Redo ``what`` (what is done is kept) or not, as the technician answers."""
        answer = self._ask("retry", str(error), "Redo", detail=f"Redo {what}? What is done is kept.", what=what)
        return answer == "done"

    def wait_start(self, text: str = "Start the procedure") -> None:
        """Wait for the technician to start (Start), or raise ``ProcedureAborted`` (Cancel)."""
        if self._ask("start", text, "Start") != "done":
            raise ProcedureAborted("aborted by the technician")

    # -- the page's side (the server's thread) ---------------------------------------------------

    @property
    def prompt(self) -> dict[str, Any] | None:
        """The open prompt's view, or None."""
        with self._lock:
            return None if self._open is None else dict(self._open.view)

    def answer(self, prompt_id: int, answer: str) -> bool:
        """The page's answer to prompt ``prompt_id``: "done" or "cancel". False when that prompt is not open."""
        if answer not in ANSWERS:
            raise ValueError(f"answer must be one of {', '.join(ANSWERS)}, got {answer!r}")
        with self._lock:
            prompt = self._open
            if prompt is None or prompt.id != prompt_id or prompt.answered.is_set():
                return False
            prompt.answer = answer
            self._open = None
        prompt.answered.set()
        return True

    def close(self) -> None:
        """The server stops: an open prompt ends the procedure (``ProcedureAborted``), as a closed terminal does."""
        with self._lock:
            self._closed = True
            prompt, self._open = self._open, None
        if prompt is not None and not prompt.answered.is_set():
            prompt.answer = "closed"
            prompt.answered.set()
