"""Reading a user's YAML strictly: world files, `--set` values, a run's config.yaml.

PyYAML's safe loader keeps the last of two equal keys (`speed: 0.5` then `speed: 5.0` trains at 5.0
without a word) and expands aliases without limit (a 313-byte file of nested aliases is 10^8
elements: a minute of loading, then an error message of hundreds of MB). `StrictLoader` refuses
both, with one line naming the key and line, or the expansion: a config never needs more than a
few repeated nodes.
"""

from __future__ import annotations

import yaml

# the nodes aliases may add in all, beyond the document's own: a world file repeating a few ranges
# stays far below it, a "billion laughs" passes it at its second level
MAX_ALIAS_NODES = 1000


class RefusedYAML(yaml.YAMLError):
    """Valid YAML that a config must not be: a duplicate key, or aliases expanding too far."""


class StrictLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` that refuses duplicate mapping keys and aliases beyond MAX_ALIAS_NODES."""

    def construct_document(self, node):
        # aliases are the same node objects as their anchors: counted per object, nothing is expanded
        nodes = _unique(node)
        _expanded(node, {}, set(), cap=len(nodes) + MAX_ALIAS_NODES)
        return super().construct_document(node)

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # "<<" merges a mapping in, and an explicit key may override what it brings
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:  # an unhashable key: the base constructor says so
                    continue
                if first is not key_node:
                    line, first_line = key_node.start_mark.line + 1, first.start_mark.line + 1
                    earlier = "earlier on that line" if line == first_line else f"on line {first_line}"
                    raise RefusedYAML(f"duplicate key {key!r} on line {line} (first {earlier})")
        return super().construct_mapping(node, deep=deep)


def _children(node):
    if isinstance(node, yaml.SequenceNode):
        return node.value
    if isinstance(node, yaml.MappingNode):
        return [child for pair in node.value for child in pair]
    return []


def _expanded(node, sizes: dict, open_nodes: set, cap: int) -> int:
    """The nodes of `node` with every alias expanded, memoized per node; RefusedYAML as soon as a
    part of the document is bigger than `cap`."""
    if id(node) in sizes:
        return sizes[id(node)]
    if id(node) in open_nodes:
        raise RefusedYAML("an alias refers to a node that contains it (a recursive structure)")
    open_nodes.add(id(node))
    size = 1 + sum(_expanded(child, sizes, open_nodes, cap) for child in _children(node))
    if size > cap:
        raise RefusedYAML(
            f"its aliases expand it by more than {MAX_ALIAS_NODES} nodes (a config repeats a few values at most)"
        )
    open_nodes.discard(id(node))
    sizes[id(node)] = size
    return size


def _unique(node) -> set:
    seen, stack = set(), [node]
    while stack:
        current = stack.pop()
        if id(current) not in seen:
            seen.add(id(current))
            stack.extend(_children(current))
    return seen


def load_yaml(text: str, source: str):
    """The data of one YAML document, read by StrictLoader; ValueError naming `source` (a path or a
    flag) in one line if it is not valid YAML or is refused."""
    try:
        return yaml.load(text, Loader=StrictLoader)
    except RecursionError:
        raise ValueError(f"{source} is nested too deeply to be a config") from None
    except RefusedYAML as error:
        raise ValueError(f"{source}: {error}") from None
    except yaml.YAMLError as error:
        raise ValueError(f"{source} is not valid YAML ({_first_line(error)})") from None


def _first_line(error: yaml.YAMLError) -> str:
    problem, mark = getattr(error, "problem", None), getattr(error, "problem_mark", None)
    if problem and mark is not None:
        return f"{problem}, line {mark.line + 1}"
    return str(error).splitlines()[0]
