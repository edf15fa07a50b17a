"""``wpmec node list|info`` and ``wpmec topic list|info|echo|hz|bw``: the command lines of
``introspect.py`` (ros2cli's verbs and options, for machines without a full ROS 2 install)."""
from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Callable

from ..introspect import (BW_WINDOW, DEFAULT_SPIN_TIME, DEFAULT_TRUNCATE_LENGTH, HZ_WINDOW,
                          IntrospectionError, node_info, node_list, topic_bw, topic_echo, topic_hz,
                          topic_info, topic_list)


# ---------------------------------------------------------------------------------------------
# The command line


def _positive_int(text: str) -> int:
    v = int(text)
    if v <= 0:
        raise argparse.ArgumentTypeError("must be a positive integer")
    return v


def _non_negative_float(text: str) -> float:
    v = float(text)
    if not v >= 0 or math.isinf(v):
        raise argparse.ArgumentTypeError("must be a finite number >= 0")
    return v


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--spin-time", type=_non_negative_float, default=DEFAULT_SPIN_TIME,
                   metavar="S", help="seconds to wait for discovery before answering "
                   "(default: %(default)s; there is no ros2 daemon here)")


def _qos(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("QoS of the subscription (default: match the publishers)")
    g.add_argument("--qos-reliability", choices=("reliable", "best_effort"))
    g.add_argument("--qos-durability", choices=("volatile", "transient_local"))
    g.add_argument("--qos-depth", type=_positive_int, default=10, metavar="N",
                   help="keep_last depth (default: %(default)s)")


def _run(fn: Callable) -> Callable:
    def run(args) -> int:
        try:
            result = fn(args, sys.stdout, sys.stderr)
            return result if isinstance(result, int) else 0
        except IntrospectionError as exc:
            print(f"wpmec {args.command} {args.verb}: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            return 0
        except BrokenPipeError:  # e.g. `| head`: stop quietly
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return 0
    return run


def register(sub, name: str, help: str) -> None:
    """Register ``wpmec node ...`` or ``wpmec topic ...``."""
    {"node": _register_node, "topic": _register_topic}[name](sub, name, help)


def _register_node(sub, name: str, help: str) -> None:
    node = sub.add_parser(name, help=help,
                          description="Nodes on the ROS_DOMAIN_ID domain, like `ros2 node`.")
    nv = node.add_subparsers(dest="verb", required=True, metavar="{list,info}")
    p = nv.add_parser("list", help="output a list of available nodes")
    p.add_argument("-a", "--all", action="store_true", help="display all nodes even hidden ones")
    p.add_argument("-c", "--count-nodes", action="store_true",
                   help="only display the number of nodes discovered")
    _common(p)
    p.set_defaults(func=_run(node_list))
    p = nv.add_parser("info", help="output information about a node")
    p.add_argument("node_name", help="fully qualified node name, e.g. /simulator")
    p.add_argument("--include-hidden", action="store_true",
                   help="display hidden topics, services, and actions as well")
    _common(p)
    p.set_defaults(func=_run(node_info))



def _register_topic(sub, name: str, help: str) -> None:
    topic = sub.add_parser(name, help=help,
                           description="Topics on the ROS_DOMAIN_ID domain, like `ros2 topic`.")
    tv = topic.add_subparsers(dest="verb", required=True, metavar="{list,info,echo,hz,bw}")
    p = tv.add_parser("list", help="output a list of available topics")
    p.add_argument("-t", "--show-types", action="store_true",
                   help="additionally show the topic type")
    p.add_argument("-c", "--count-topics", action="store_true",
                   help="only display the number of topics discovered")
    p.add_argument("--include-hidden-topics", action="store_true",
                   help="consider hidden topics as well")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="list full details about each topic")
    _common(p)
    p.set_defaults(func=_run(topic_list))

    p = tv.add_parser("info", help="print information about a topic")
    p.add_argument("topic_name", help="name of the ROS topic to get info (e.g. '/wpmec/state')")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="print detailed information like the node name, node namespace, topic "
                   "type, GUID and QoS profile of the publishers and subscribers to this topic")
    _common(p)
    p.set_defaults(func=_run(topic_info))

    p = tv.add_parser("echo", help="output messages from a topic",
                      description="Print each message as YAML (like ros2 topic echo); a "
                      "sensor_msgs/msg/PointCloud2 prints its points as a table, one column per "
                      "PointField.")
    p.add_argument("topic_name", help="name of the ROS topic to listen to (e.g. '/wpmec/state')")
    p.add_argument("message_type", nargs="?",
                   help="type of the ROS message (e.g. 'std_msgs/msg/String'); default: the "
                   "type the graph reports")
    p.add_argument("--once", action="store_true", help="print the first message received and "
                   "then exit")
    p.add_argument("--field", metavar="PATH",
                   help="echo a selected field of the message, e.g. 'header.stamp' or 'data[4]'")
    p.add_argument("--csv", action="store_true", help="output all recursive fields separated by "
                   "commas; a PointCloud2 prints one line per point, at full precision")
    p.add_argument("--full-length", "-f", action="store_true",
                   help="output all elements of arrays, strings and point tables")
    p.add_argument("--truncate-length", "-l", type=_positive_int,
                   default=DEFAULT_TRUNCATE_LENGTH, metavar="N",
                   help="truncate arrays, strings and point tables to N (default: %(default)s)")
    p.add_argument("--no-arr", action="store_true", help="don't print array fields of messages")
    p.add_argument("--no-str", action="store_true", help="don't print string fields of messages")
    p.add_argument("--flow-style", action="store_true", help="print collections in flow style")
    p.add_argument("--no-decode", action="store_true",
                   help="print a PointCloud2 like ros2 topic echo (data as bytes), no table")
    p.add_argument("--raw", action="store_true",
                   help="print the serialized (CDR) bytes of each message")
    p.add_argument("--timeout", type=_non_negative_float, metavar="S",
                   help="stop after S seconds (with --once: fail if nothing came)")
    _qos(p)
    _common(p)
    p.set_defaults(func=_run(topic_echo))

    for verb, fn, window, text in (("hz", topic_hz, HZ_WINDOW, "print the average publishing "
                                    "rate (min/max/std dev of the intervals) every second"),
                                   ("bw", topic_bw, BW_WINDOW, "print the bandwidth used by a "
                                    "topic (serialized size) every second")):
        p = tv.add_parser(verb, help=text)
        p.add_argument("topic_name", help="name of the ROS topic to listen to")
        p.add_argument("--window", "-w", type=_positive_int, default=window, metavar="WINDOW",
                       help="window size, in # of messages (default: %(default)s)")
        p.add_argument("--duration", type=_non_negative_float, metavar="S",
                       help="stop after S seconds (default: until Ctrl-C)")
        p.add_argument("--timeout", type=_non_negative_float, metavar="S",
                       help="give up if the topic does not appear within S seconds")
        _qos(p)
        _common(p)
        p.set_defaults(func=_run(fn))
