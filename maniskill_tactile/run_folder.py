"""A stage's output folder (--out): whether it is there, what it holds, and what --resume and
--overwrite do with it, in one wording for every stage.

A folder holds one run of one stage, recorded in a JSON file of the options that define its
content (`RunFolder.record_files`). Of a given run's options a folder is
- done: the run is finished,
- resumable: the stage can continue it from what it saved,
- fresh: nothing of it can be continued (empty, missing, or killed before its first save).
A stage decides done and resumable from its own files; this module owns the rest: --resume
continues only a run of the same options, --overwrite deletes only a folder the stage wrote,
and a folder that holds anything is never written into by a run that did not ask to.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from maniskill_tactile.atomic import write_json
from maniskill_tactile.records import as_record, first_difference

Status = Literal["done", "resumable", "fresh"]
DONE: Status = "done"
RESUMABLE: Status = "resumable"
FRESH: Status = "fresh"
EXCLUSIVE = "--resume and --overwrite exclude each other"
OVERWRITE_REMEDY = "pass --overwrite to replace it"


def check_run_options(resume: bool, overwrite: bool) -> None:
    if resume and overwrite:
        raise ValueError(EXCLUSIVE)


@dataclass(kw_only=True)
class RunOptions:
    """How a stage's run is made, not what it makes: the output folder and what to do with one
    that holds a run. Each stage's config nests a subclass of its own as `run` (the command line
    spells its options without a prefix: --out, --resume), which adds the stage's preset and its
    other options of this kind: the budget a resume may raise, the workers or device it runs
    on. A stage records the rest of its config (`content`): what a resume must match."""

    out: Path
    resume: bool = False
    """continue the run in OUT from what it saved (killed, or asked for a larger budget)"""
    overwrite: bool = False
    """delete OUT first: only a folder of this stage (any other folder is refused)"""

    def check(self) -> None:
        check_run_options(self.resume, self.overwrite)

    def check_at_least_one(self, *names: str) -> None:
        """Counts such as the budget and the workers: each >= 1."""
        for name in names:
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')}={getattr(self, name)} is not allowed; it must be >= 1")


def build_config(config_class, **options):
    """A stage config from options named as its command line names them: its run options
    (`out`, `resume`, `workers`, ...) go into its nested record, the others where they are."""
    hints = typing.get_type_hints(config_class)
    field = next(f.name for f in dataclasses.fields(config_class)
                 if isinstance(hints[f.name], type) and issubclass(hints[f.name], RunOptions))
    names = {f.name for f in dataclasses.fields(hints[field])}
    run = hints[field](**{k: options.pop(k) for k in list(options) if k in names})
    return config_class(**{field: run}, **options)


def content(config) -> dict:
    """A stage config's record: every option but its run options, as it reads back from JSON."""
    return as_record({name: value for name, value in dataclasses.asdict(config).items()
                      if not isinstance(getattr(config, name), RunOptions)})


def check_output_folder(out: Path, option: str = "--out") -> None:
    """An output folder that is a file is refused by name, before any work."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option}={str(out)!r} is a file, not a folder (a new one or one this stage wrote)")


def check_clearable(out: Path, ours: bool, what: str) -> None:
    """What `clear_for_overwrite` refuses, without deleting anything."""
    check_output_folder(out)
    if not out.exists() or not any(out.iterdir()):
        return
    if not ours:
        raise ValueError(f"--overwrite: {str(out)!r} is not {what}; refusing to delete it")
    if Path.cwd().resolve().is_relative_to(out.resolve()):
        raise ValueError(f"--overwrite: {str(out)!r} holds the working directory; refusing to delete it")


def clear_for_overwrite(out: Path, ours: bool, what: str) -> None:
    """`--overwrite`: delete the output folder `out`, but only a folder this stage wrote (`ours`:
    its record file is there) and never one that holds the working directory (`--out ""` is
    the working directory). An empty folder is left as it is."""
    check_clearable(out, ours, what)
    if out.exists() and any(out.iterdir()):
        shutil.rmtree(out)


def _value_at(record, dotted: str):
    for key in dotted.split("."):
        record = record.get(key) if isinstance(record, dict) else None
    return record


class OtherOptions(ValueError):
    """A folder holds a run of other options than the ones asked for: `finding` says which,
    `remedy` what the command can do about it."""

    def __init__(self, finding: str, remedy: str):
        super().__init__(f"{finding}; {remedy}")
        self.finding, self.remedy = finding, remedy

    def __reduce__(self):
        # by its two fields: a run's error crosses from a worker process or a Ray task to the pipeline
        return type(self), (self.finding, self.remedy)


def refuse_other_options(out: Path, stage: str, recorded: dict, requested: dict,
                         remedy: str = OVERWRITE_REMEDY) -> None:
    """Raises OtherOptions naming the first option in which the two records differ (none: returns)."""
    changed = first_difference(recorded, requested)
    if changed:
        raise OtherOptions(f"{str(out)!r} holds {stage} made with other options (first difference: {changed!r}, "
                           f"{_value_at(recorded, changed)!r} there, {_value_at(requested, changed)!r} asked)", remedy)


@dataclass(frozen=True)
class RunFolder:
    """The output folder of one stage. `stage` names its runs with their article (messages say
    "OUT holds a training run"); `record_files` are where its record may be, the first where a
    run writes it (a collection's moves to meta/ when it is finished)."""

    out: Path
    stage: str
    record_files: tuple[str, ...]

    @property
    def record_path(self) -> Path:
        found = [self.out / name for name in self.record_files if (self.out / name).is_file()]
        return found[0] if found else self.out / self.record_files[0]

    def holds_run(self) -> bool:
        return self.record_path.is_file()

    def is_empty(self) -> bool:
        return not self.out.exists() or (self.out.is_dir() and not any(self.out.iterdir()))

    def recorded(self) -> dict:
        return json.loads(self.record_path.read_text())

    def refuse_other_options(self, requested: dict, recorded: dict | None = None,
                             remedy: str = OVERWRITE_REMEDY) -> None:
        refuse_other_options(self.out, self.stage, self.recorded() if recorded is None else recorded, requested,
                             remedy)

    def check(self, requested: dict, status: Callable[[], Status], resume: bool, overwrite: bool,
              recorded: Callable[[], dict] | None = None, resume_done: bool = True) -> Status:
        """Every refusal of `open`, touching nothing; -> the status the run would start from."""
        check_run_options(resume, overwrite)
        check_output_folder(self.out)
        if overwrite:
            check_clearable(self.out, self.holds_run(), self.stage)
            return FRESH
        recorded = recorded or self.recorded
        state = status()
        if state == DONE and not resume_done:
            raise ValueError(f"{str(self.out)!r} holds {self.stage} that is finished; give another --out, or "
                             f"{OVERWRITE_REMEDY}" + (" (instead of --resume)" if resume else ""))
        if resume:
            if not self.holds_run():
                raise ValueError(f"--resume: {str(self.out)!r} holds no {self.stage.split(' ', 1)[1]} to resume "
                                 f"({self.record_files[0]} missing)")
            if state != FRESH:  # a run killed before its first save has nothing to keep, so nothing to compare
                self.refuse_other_options(requested, recorded())
            return state
        if not self.is_empty():
            if not self.holds_run():
                raise ValueError(f"{str(self.out)!r} exists and is not {self.stage}; give another --out")
            self.refuse_other_options(requested, recorded())
            raise ValueError(f"{str(self.out)!r} holds {self.stage}; pass --resume to continue it or --overwrite "
                             "to replace it")
        return FRESH

    def open(self, requested: dict, status: Callable[[], Status], resume: bool, overwrite: bool,
             recorded: Callable[[], dict] | None = None, resume_done: bool = True,
             written: dict | None = None) -> Status:
        """Make the folder ready for a run of the options `requested` (its record) and write that
        record; -> the status it starts from (fresh: from nothing). `status()` is the stage's
        answer for the folder as it is, `recorded()` the record there as comparable to
        `requested` (default: the file as it is). `resume_done`: whether --resume may reopen
        a finished run (a training run to more steps; not a merged dataset). `written`: what
        the record file gets, where it holds more than `requested` (default: `requested`)."""
        state = self.check(requested, status, resume, overwrite, recorded, resume_done)
        if resume and state == FRESH and not self.is_empty():
            print(f"--resume: {str(self.out)!r} has no checkpoint yet (nothing saved to continue from); "
                  "starting it over")
        if overwrite or state == FRESH:
            clear_for_overwrite(self.out, self.holds_run(), self.stage)  # refused in `check` unless ours
        self.out.mkdir(parents=True, exist_ok=True)
        write_json(self.out / self.record_files[0], requested if written is None else written)
        return state
