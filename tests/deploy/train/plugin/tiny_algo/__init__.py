"""A plugin algorithm that lives outside the scenaug package: a linear policy that
imitates the actions in its replay. Its distribution registers it with one entry
point (``[scenaug.algorithms] tiny_linear = tiny_algo:SPEC``); nothing in scenaug
names it. Only this module is imported to read the registry line."""

from scenaug.common.config.method import AlgorithmSpec

SPEC = AlgorithmSpec("tiny_linear", "tiny_algo.learning:TinyLinear", "tiny_algo.acting:TinyAgent", section="sac")
