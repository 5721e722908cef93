"""The config framework that the aid's config (:mod:`walkaid.config`) and the training config
(:mod:`walkaid.train.config`) are built on: strict sections, YAML read defensively, errors
a person can act on, and one commented-YAML writer.

- :class:`Section` is the base of every config model: unknown keys are errors (a typo never
  silently falls back to a default), values are not coerced (``"yes"`` is not a bool), and
  every number is finite.
- :func:`read_yaml` reads the text: at most :data:`MAX_CONFIG_BYTES`, UTF-8, no YAML aliases
  (an alias bomb expands exponentially), no key given twice (a second section would silently
  replace the first; a key's replaced value is checked too, :func:`replaced_value_problems`); it returns
  the data and the line of every key. ``2e-4`` is a number, as
  in YAML 1.2 (PyYAML alone reads it as a string).
- :func:`validate` turns pydantic's errors into :class:`ConfigError` lines
  ``file:line: key.path: bad value is not allowed: what is wrong (the key's description)``;
  :func:`check` gives every such problem at once (a :class:`Problem`: its line and text, written
  out in the file's order), with what is known of the keys that are valid (for the checks a
  config needs beyond its own values: a file that must exist...).
- A section's checks *between* its keys (t_enter < t_exit) are :meth:`Section.cross_field_problems`,
  every one listed; they run only on a section whose keys are each valid.
- :func:`commented_yaml` writes a config with every key commented with its meaning and bounds;
  the file reads back as the same config.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from dataclasses import dataclass, field, replace
from typing import Any, Generic, Sequence, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from walkaid.errors import UserError

# A config is a few kilobytes; anything much larger is a mistake or an attack.
MAX_CONFIG_BYTES = 256 * 1024

Model = TypeVar("Model", bound=BaseModel)


class Section(BaseModel):
    """Base of every config model: strict, no unknown keys, finite numbers, checked on assignment."""

    model_config = ConfigDict(extra="forbid", strict=True, validate_assignment=True, allow_inf_nan=False)

    def cross_field_problems(self) -> list[str]:
        """What is wrong between this section's keys, each valid on its own: one line each, empty when nothing.

        Override it rather than adding a ``model_validator``: every line is listed, not only the first.
        """
        return []

    @model_validator(mode="after")
    def _keys_agree(self) -> "Section":
        problems = self.cross_field_problems()
        if problems:  # one message, a line per problem; validate() lists each line as a problem of its own
            raise ValueError("\n".join(problems))
        return self


def _checks_across_keys(model: type[BaseModel]) -> bool:
    """Whether ``model`` has checks between its keys (which cannot run while one of its keys is invalid)."""
    return getattr(model, "cross_field_problems", None) is not Section.cross_field_problems


class ConfigError(UserError):
    """Invalid config: ``problems`` holds one line per problem."""

    def __init__(self, source: str, problems: list[str], notes: list[str] | None = None):
        self.source = source
        self.problems = problems
        # What could not be checked because of a problem listed (a section's keys against each other): not errors.
        self.notes = list(notes or [])
        super().__init__("\n".join(problems) if problems else f"{source}: invalid config")

    def __reduce__(self):  # so that it crosses from a worker process intact (evaluate --jobs)
        return type(self), (self.source, self.problems, self.notes)


@dataclass(frozen=True)
class Problem:
    """One problem (or note) of a config file: the line it is about (None: the whole file) and what is wrong."""

    line: int | None
    text: str  # "key.path: what is wrong"

    def at(self, source: str) -> str:
        """The line a person reads: ``file:line: text`` (``file: text`` for the whole file)."""
        return f"{source}:{self.line}: {self.text}" if self.line else f"{source}: {self.text}"


@dataclass(frozen=True)
class Duplicate(Problem):
    """A key given twice: the later value counts, as YAML has it. For a key of a section (not a section),
    the value it replaced and that value's line, so that what is wrong with it is listed too
    (:func:`replaced_value_problems`): a caregiver who deletes the later line then meets no new error."""

    path: tuple = ()
    replaced_line: int | None = None
    replaced: Any = field(default=None, compare=False, repr=False)  # a YAML node while reading, then its value


def in_file_order(problems: list[Problem], source: str) -> list[str]:
    """The lines a person reads, in the order of the lines they are about (the whole file's first)."""
    return [problem.at(source) for problem in sorted(problems, key=lambda problem: problem.line or 0)]


class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """The safe loader, reading ``1e-3`` and ``2E+4`` as numbers (YAML 1.2), not strings."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$"), list("-+0123456789.")
)


# --------------------------------------------------------------------------- reading


def read_config_file(path: str | Path, what: str, hint: str) -> bytes:
    """The bytes of a config file, or a :class:`ConfigError`.

    ``what`` names the kind of file in messages ("a walkaid config"); ``hint`` says how to get one when it is missing.
    """
    p = Path(path)
    if not p.exists():
        raise ConfigError(str(p), [f"{p}: no such config file ({hint})"])
    if p.is_dir():
        raise ConfigError(str(p), [f"{p}: is a folder, not a config file"])
    try:
        size = p.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(str(p), [f"{p}: {size} bytes; {what} is at most {MAX_CONFIG_BYTES} bytes"])
        with open(p, "rb") as f:
            return f.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(str(p), [f"{p}: cannot read: {exc.strerror}"]) from None


def _key_name(path: tuple) -> str:
    return ".".join(str(p) for p in path) or "(top level)"


def _line_index(node: yaml.Node, source: str, duplicates: list[Problem] | None = None) -> dict[tuple, int]:
    """Map each key path of a composed YAML document to its 1-based line number.

    Refuses (:class:`ConfigError`) a key given twice in one mapping, naming both lines; with a
    ``duplicates`` list, adds that line to it instead (the later value counts, as YAML has it).
    """
    out: dict[tuple, int] = {}
    stack: list[tuple[yaml.Node, tuple]] = [(node, ())]
    while stack:
        current, path = stack.pop()
        if isinstance(current, yaml.MappingNode):
            first_line: dict[Any, int] = {}
            given_before: dict[Any, tuple[int, yaml.Node]] = {}  # the latest line and value of each key so far
            last_value = {key_node.value: value_node for key_node, value_node in current.value
                          if isinstance(key_node, yaml.ScalarNode)}  # a key given twice: YAML keeps the later value
            for key_node, value_node in current.value:
                line = key_node.start_mark.line + 1
                if not isinstance(key_node, yaml.ScalarNode):  # `[a, b]: c` or `{a: 1}: c`
                    raise ConfigError(source, [f"{source}:{line}: {_key_name(path)}: a key must be a plain name, "
                                               "not a list or a mapping"])
                key_path = path + (key_node.value,)
                if key_node.value in first_line:
                    section = len(key_path) == 1 and isinstance(value_node, yaml.MappingNode)
                    again = ("give each section once: put its keys together under one, or replace the old section "
                             "with the one pasted in" if section else "give each key once")
                    text = f"{_key_name(key_path)}: duplicate key (first given at line {first_line[key_node.value]}); {again}"
                    if duplicates is None:
                        raise ConfigError(source, [f"{source}:{line}: {text}"])
                    replaced_line, replaced = given_before[key_node.value]
                    if len(key_path) == 1 and isinstance(replaced, yaml.MappingNode):  # a section: its keys come with it
                        replaced_line, replaced = None, None
                    duplicates.append(Duplicate(line, text, key_path, replaced_line, replaced))
                first_line.setdefault(key_node.value, line)
                given_before[key_node.value] = (line, value_node)
                if value_node is last_value[key_node.value]:  # the lines of the value that counts
                    out[key_path] = line
                    stack.append((value_node, key_path))
        elif isinstance(current, yaml.SequenceNode):
            for i, item in enumerate(current.value):
                out[path + (i,)] = item.start_mark.line + 1
                stack.append((item, path + (i,)))
    return out


def _refuse_aliases(text: str, source: str, what: str) -> None:
    """A YAML alias shares a node, and nested aliases expand exponentially: refused before composing."""
    for event in yaml.parse(text, Loader=_Loader):
        if isinstance(event, yaml.AliasEvent):
            raise ConfigError(source, [f"{source}:{event.start_mark.line + 1}: YAML aliases (*{event.anchor}) are not "
                                       f"allowed in {what}; write the value out"])


def _yaml_hint(line: str, problem: str) -> str:
    """What a person most likely did, for PyYAML's words: a tab, or a key indented unlike its neighbours."""
    if "\t" in line:
        return " (a tab: indent with spaces, two per level; YAML takes no tabs)"
    if any(words in problem for words in ("did not find expected key", "mapping values are not allowed",
                                           "expected <block end>")):
        return (" (check the indentation: a section's keys are indented by the same number of spaces, two, "
                "and a section's name not at all)")
    return ""


def read_yaml(text: str | bytes, source: str, root: type[BaseModel] | None, what: str,
              duplicates: list[Problem] | None = None) -> tuple[dict, dict[tuple, int]]:
    """The mapping a config file holds (empty for an empty file) and the line of each key path.

    ``root`` is the model the mapping is for (its keys are named when the file is not a
    mapping; None for a file validated otherwise, such as a walk's walk.yaml); ``what`` names
    the file in messages ("a walkaid config"). A key given twice is refused, or with a
    ``duplicates`` list, added to it as a :class:`Problem` (so it is listed beside the others).
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise ConfigError(source, [f"{source}: not a text file ({what} is UTF-8 YAML)"]) from None
    if "\x00" in text:
        raise ConfigError(source, [f"{source}: not a text file ({what} is UTF-8 YAML)"])
    if len(text) > MAX_CONFIG_BYTES:
        raise ConfigError(source, [f"{source}: {len(text)} characters; {what} is at most {MAX_CONFIG_BYTES} bytes"])
    try:
        _refuse_aliases(text, source, what)
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            lines = _line_index(node, source, duplicates) if node is not None else {}
            data = loader.construct_document(node) if node is not None else None
            for i, problem in enumerate(duplicates or []):  # the values YAML dropped, as values
                if isinstance(problem, Duplicate) and isinstance(problem.replaced, yaml.Node):
                    duplicates[i] = replace(problem, replaced=loader.construct_object(problem.replaced, deep=True))
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{source}:{mark.line + 1}" if mark else source
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        hint = _yaml_hint(text.splitlines()[mark.line] if mark and mark.line < len(text.splitlines()) else "", problem)
        raise ConfigError(source, [f"{where}: not valid YAML: {problem}{hint}"]) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        kind = type(data).__name__
        allowed = f" (allowed: {', '.join(root.model_fields)})" if root is not None else ""
        raise ConfigError(source, [f"{source}:1: {what} must be a mapping of {'sections' if root else 'keys'}{allowed}, not a {kind}"])
    return data, lines


# --------------------------------------------------------------------------- validating


def refuse_another_kind(data: dict, source: str, what: str, hint: str, allowed: Sequence[str], noun: str,
                        other: tuple[frozenset[str], str] | None = None) -> None:
    """One line, not a line per unknown key, for a file that is plainly not ``what``: a recorded walk's walk.yaml;
    ``other`` = (keys only that kind has, what it is: "a training config (...)"); or a mapping none of whose
    keys is ``allowed`` (each a ``noun``: "section"). ``hint`` says how to get the right file."""
    kind = data.get("format")
    if isinstance(kind, str) and kind.startswith("walkaid-walk/"):
        raise ConfigError(source, [f"{source}: a recorded walk's walk.yaml ({kind}), not {what}; {hint}"])
    if other is not None and other[0] & set(data):
        raise ConfigError(source, [f"{source}: {other[1]}, not {what}; {hint}"])
    keys = [str(key) for key in data]
    if len(keys) >= 2 and not set(keys) & set(allowed):
        shown = ", ".join(keys[:6]) + (", ..." if len(keys) > 6 else "")
        raise ConfigError(source, [f"{source}: none of its keys ({shown}) is a {noun} of {what} (allowed: "
                                   f"{', '.join(allowed)}): is it the right file? {hint}"])


def _model_at(root: type[BaseModel], path: tuple) -> type[BaseModel] | None:
    """The pydantic model class that owns the mapping at ``path`` (for 'allowed keys')."""
    model: type[BaseModel] = root
    for key in path:
        field = model.model_fields.get(str(key))
        annotation = getattr(field, "annotation", None) if field else None
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            model = annotation
        else:
            return None
    return model


def _key_path(root: type[BaseModel], error: dict[str, Any]) -> tuple:
    """The key path an error is about, without pydantic's extra loc parts (validator and union member names)."""
    loc = tuple(part for part in error["loc"] if not (isinstance(part, str) and part.startswith("function-")))
    # pydantic reports union members as extra loc parts ('int', 'str'); drop what is not a real key.
    real: list = []
    model: type[BaseModel] | None = root
    for part in loc:
        if model is not None and isinstance(part, str) and (part in model.model_fields or error["type"] == "extra_forbidden"):
            real.append(part)
            model = _model_at(root, tuple(real))
        elif isinstance(part, int):
            real.append(part)
    return tuple(real)


def _describe(root: type[BaseModel], error: dict[str, Any], lines: dict[tuple, int]) -> list[Problem]:
    """The problems of one pydantic error: one, or one per problem of a section's :meth:`Section.cross_field_problems`."""
    real = list(_key_path(root, error))
    key = _key_name(tuple(real))
    line = _line_of(tuple(real), lines)
    if error["type"] == "extra_forbidden":
        parent = _model_at(root, tuple(real[:-1]))
        allowed = ", ".join(parent.model_fields) if parent else ""
        return [Problem(line, f"{key}: unknown key (allowed here: {allowed})")]
    value = error.get("input")
    # as the YAML says it: null, true, false (not Python's None, True, False)
    shown = ("null" if value is None else str(value).lower() if isinstance(value, bool)
             else repr(value) if not isinstance(value, dict) else "a mapping")
    if len(shown) > 60:
        shown = shown[:57] + "..."
    message = error["msg"].removeprefix("Value error, ")
    if isinstance(value, str) and re.fullmatch(r"-?\d+,\d+", value.strip()):
        message += f" (a decimal point, not a comma: {value.strip().replace(',', '.')})"
    if error["type"] == "model_type" and real:  # not "... instance of CameraConfig": a caregiver never sees a class
        message = "a section holds keys, each on its own indented line below its name (or leave the section out)"
    description = ""
    owner = _model_at(root, tuple(real[:-1])) if real else None
    if owner is not None and real and str(real[-1]) in owner.model_fields:
        description = owner.model_fields[str(real[-1])].description or ""
    hint = f" ({description})" if description and error["type"] != "value_error" else ""
    if error["type"] == "value_error" or error["type"] == "model_type" and not real:
        return [Problem(_keys_line(part, tuple(real), lines) or line, f"{key}: {part}") for part in message.split("\n")]
    return [Problem(line, f"{key}: {shown} is not allowed: {message}{hint}")]


def _line_of(path: tuple, lines: dict[tuple, int]) -> int | None:
    """The line of a key path (of its nearest enclosing key the file gives), or None (the whole file)."""
    return next((lines[path[:n]] for n in range(len(path), 0, -1) if path[:n] in lines), None)


def _keys_line(problem: str, section: tuple, lines: dict[tuple, int]) -> int | None:
    """The line of the first key a check between a section's keys names ("t_enter (0.8) must be below
    t_exit (0.6)") that the file gives, else None (the section's line then)."""
    for name in [problem.split(" ", 1)[0], *re.findall(r"\b([a-z][a-z0-9_]*) \(", problem)]:
        if (*section, name) in lines:
            return lines[(*section, name)]
    return None


def _across_keys(root: type[BaseModel], error: dict[str, Any], path: tuple) -> bool:
    """Whether ``error`` is a model's check between its keys (its keys are then each valid), not a key's own."""
    return error["type"] == "value_error" and (not path or _model_at(root, path) is not None)


@dataclass
class Checked(Generic[Model]):
    """What :func:`check` found: the config (None when anything is wrong), its problems, and notes."""

    source: str
    lines: dict[tuple, int]
    config: Model | None
    problems: list[Problem]
    notes: list[Problem]
    # Every key of every section (and every top-level key) whose own value is valid: its value as given (the default
    # where the file does not give it), for the checks beyond the values (a file that must exist), which can run on
    # it whatever else is wrong.
    valid: dict[tuple, Any] = field(default_factory=dict)

    def line(self, path: tuple) -> int | None:
        """The line of a key path (of its section where the key is not given), or None (the whole file)."""
        return _line_of(path, self.lines)

    def add(self, path: tuple, problem: str) -> None:
        """One more problem, about the key at ``path``: ``key.path: problem`` at its line; the config is then None."""
        self.add_problems([Problem(self.line(path), f"{_key_name(path)}: {problem}")])

    def add_problems(self, problems: list[Problem]) -> None:
        """More problems (a key given twice, a file a key names that is wrong); the config is then None if any."""
        if problems:
            self.problems.extend(problems)
            self.config = None

    def raise_if_any(self) -> Model:
        """The config, or a :class:`ConfigError` with every problem found, in the file's order."""
        if self.problems or self.config is None:
            raise ConfigError(self.source, in_file_order(self.problems, self.source), in_file_order(self.notes, self.source))
        return self.config


def _valid_values(root: type[BaseModel], data: dict, bad: set[tuple]) -> dict[tuple, Any]:
    def at_fault(path: tuple) -> bool:
        return any(path[:n] in bad for n in range(1, len(path) + 1))

    out: dict[tuple, Any] = {}
    for name, info in root.model_fields.items():
        annotation = info.annotation
        if _is_section(root, name):
            given = data.get(name, {})
            if at_fault((name,)) or not isinstance(given, dict):
                continue
            for key, sub in annotation.model_fields.items():
                if not at_fault((name, key)):
                    out[(name, key)] = given[key] if key in given else sub.get_default(call_default_factory=True)
        elif not at_fault((name,)):
            out[(name,)] = data[name] if name in data else info.get_default(call_default_factory=True)
    return out


def check(root: type[Model], data: dict, lines: dict[tuple, int], source: str) -> Checked[Model]:
    """Every problem of ``data`` as ``root``, and the value of every key that is valid itself.

    A section's checks between its keys run only when each of its keys is valid: for a section
    that has such checks and a key at fault, a note says they are still to come.
    """
    data = empty_sections_as_defaults(root, data)
    try:
        config = root.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
    else:
        return Checked(source, lines, config, [], [], _valid_values(root, data, set()))
    problems: list[Problem] = []
    bad: set[tuple] = set()
    for error in errors:
        path = _key_path(root, error)
        if not _across_keys(root, error, path):
            bad.add(path)
        for problem in _describe(root, error, lines):
            # A union (e.g. `int | str`) reports one error per member: keep one problem per key.
            head = problem.text.split(" is not allowed: ")[0]
            same = [i for i, p in enumerate(problems) if (p.line, p.text.split(" is not allowed: ")[0]) == (problem.line, head)]
            if same and " is not allowed: " in problem.text:
                i, text = same[0], problems[same[0]].text
                extra = problem.text.split(" is not allowed: ")[1].split(" (")[0].replace("Input should be ", "")
                problems[i] = Problem(problem.line, text.replace(" (", f" or {extra} (", 1) if " (" in text else text + f" or {extra}")
            else:
                problems.append(problem)
    notes = []
    for name, info in root.model_fields.items():
        if (_is_section(root, name) and _checks_across_keys(info.annotation)
                and (name,) not in bad and any(len(p) > 1 and p[0] == name for p in bad)):
            notes.append(Problem(_line_of((name,), lines), f"{name}: whether its keys agree with each other is checked once "
                                                           "its errors above are fixed"))
    return Checked(source, lines, None, problems, notes, _valid_values(root, data, bad))


def replaced_value_problems(root: type[BaseModel], data: dict, lines: dict[tuple, int],
                            duplicates: list[Problem]) -> list[Problem]:
    """What is wrong with each value a key given twice replaced (:class:`Duplicate`), at that value's line:
    YAML drops it, but the person who wrote it may delete the later line instead."""
    out: list[Problem] = []
    for duplicate in duplicates:
        if not isinstance(duplicate, Duplicate) or duplicate.replaced_line is None:
            continue
        *sections, key = duplicate.path
        trial = copy.deepcopy(data)
        owner = trial
        for name in sections:
            owner = owner.get(name) if isinstance(owner, dict) else None
        if not isinstance(owner, dict):
            continue
        owner[key] = duplicate.replaced
        own = f"{_key_name(duplicate.path)}: "  # its own value's problems, and its section's checks that name it
        across = f"{_key_name(tuple(sections))}: " if sections else None
        checked = check(root, trial, {**lines, duplicate.path: duplicate.replaced_line}, "<replaced>")
        out += [Problem(duplicate.replaced_line, f"{problem.text} (line {duplicate.line} gives the key again)")
                for problem in checked.problems
                if problem.text.startswith(own) and " is not allowed: " in problem.text
                or across is not None and problem.text.startswith(across) and re.search(rf"\b{re.escape(str(key))}\b", problem.text)]
    return out


def _is_section(root: type[BaseModel], name: str) -> bool:
    info = root.model_fields.get(name)
    return info is not None and isinstance(info.annotation, type) and issubclass(info.annotation, BaseModel)


def empty_sections_as_defaults(root: type[BaseModel], data: Any) -> Any:
    """``data`` with each section header whose keys are all commented out (None) as an empty section: its
    defaults (a training config's: its preset's, when this runs before the preset is merged in)."""
    if not isinstance(data, dict):
        return data
    return {name: {} if value is None and _is_section(root, name) else value for name, value in data.items()}


def validate(root: type[Model], data: dict, lines: dict[tuple, int], source: str) -> Model:
    """``root`` validated from ``data``, or a :class:`ConfigError` with one line per key at fault."""
    return check(root, data, lines, source).raise_if_any()


# --------------------------------------------------------------------------- the commented writer


def yaml_scalar(value: Any) -> str:
    """One value as inline YAML (``0.5``, ``null``, ``[0.0, 0.1]``)."""
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def _comment(model: type[BaseModel], name: str) -> str:
    """``# description [bounds]`` of one field."""
    field = model.model_fields[name]
    bounds = [f"{sym} {getattr(meta, attr)}" for meta in field.metadata
              for attr, sym in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")) if getattr(meta, attr, None) is not None]
    return f"# {field.description}" + (f" [{', '.join(bounds)}]" if bounds else "")


def commented_yaml(config: BaseModel, header: list[str], notes: dict[str, list[str]] | None = None) -> str:
    """``config`` as YAML, each section titled by its docstring and each key commented.

    ``header`` are the file's first lines (written as given, comment signs included);
    ``notes[section]`` are extra comment lines at the top of that section.
    """
    lines = list(header)
    for name in type(config).model_fields:
        value = getattr(config, name)
        if isinstance(value, BaseModel):
            lines.append(f"# {(type(value).__doc__ or '').strip().splitlines()[0]}")
            lines.append(f"{name}:")
            lines += [f"  # {note}" for note in (notes or {}).get(name, [])]
            for key in type(value).model_fields:
                lines.append("  " + _comment(type(value), key))
                lines.append(f"  {key}: {yaml_scalar(getattr(value, key))}")
        else:
            lines.append(_comment(type(config), name))
            lines.append(f"{name}: {yaml_scalar(value)}")
        lines.append("")
    return "\n".join(lines)
