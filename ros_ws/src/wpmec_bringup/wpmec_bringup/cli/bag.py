"""``wpmec bag info|play|compare|export|recover|whatif``: what a recorded run holds, and replays.

A run recorded by ``wpmec run`` (or ``ros2 run wpmec_sim recorder``) is a rosbag2 bag (MCAP) whose
``custom_data`` holds the scenario (YAML), the algorithm and the device side. From it:

* ``info``: duration, slots, topics (type, count, QoS), scenario, algorithm and the run summary
  computed from the recorded /wpmec/metrics.
* ``play``: publishes the recorded CDR bytes with their recorded timing scaled by ``--rate``
  (0 = as fast as possible) and the QoS stored in the bag, /clock included; ``--lockstep`` sends
  slot t+1 only after the live nodes' final decisions of slot t (for what-if replays).
* ``compare A B``: per-slot differences of the final decisions (alpha, tau, beta, waypoints) and
  the efficiency each bag's decisions give on the recorded states, re-simulated with the physics
  core (one slot from each state; the state carries everything a slot's accounting needs).
* ``export --csv DIR``: per-slot metrics and final decisions as CSV files.
* ``recover``: rebuild a bag whose recorder was killed (every completed chunk).
* ``whatif``: play the recorded states into a live device_scheduler + policy (any algorithm),
  record their decisions into a new bag and compare it with the original.

A bag that is missing, corrupt, truncated or not a rosbag2/MCAP bag gives one line on stderr
and exit code 2.
"""
from __future__ import annotations

import argparse

import json
import os
import struct
import sys
from pathlib import Path
from typing import Any, Callable


from wpmec_scheduler.algorithms import algorithm_names
from wpmec_scheduler.device_side import DEVICE_SIDES
from wpmec_sim.bag import BagError, open_bag, recover_bag
from wpmec_sim.config import ConfigError
from wpmec_sim.metrics import format_summary

from ..bag.compare import write_csv, compare_runs, export_csv, print_comparison, whatif
from ..bag.player import PlayError, PlayOptions, Player
from ..bag.run_data import format_ns, info_dict, load_run

EXIT_BAD_BAG = 2

def cmd_info(args) -> int:
    d = info_dict(args.bag)
    if args.json:
        print(json.dumps(d, indent=1))
        return 0
    if args.scenario:
        print(open_bag(args.bag).custom_data.get('scenario', ''), end='')
        return 0
    lines = [
        f"bag          {d['path']}  ({len(d['files'])} file{'s' * (len(d['files']) != 1)}, "
        f"{d['bytes'] / 1024:.1f} KiB)",
        f"duration     {d['duration_s']:.3f} s  ({format_ns(d['start_ns'])} .. {format_ns(d['end_ns'])})",
        f"messages     {d['message_count']}",
    ]
    if d['slots']:
        lines.append(f"slots        {d['slots']} ({d['first_slot']}..{d['last_slot']})")
    else:
        lines.append('slots        0 (no slot-stamped topic: metrics, state or decisions)')
    sc = d['scenario']
    if sc:
        lines.append(f"scenario     M={sc['num_devices']} U={sc['num_uavs']} APs={sc['num_aps']} "
                     f"seed={sc['seed']} T={sc['slot_length']} s")
    else:
        lines.append(f"scenario     unknown: {d['scenario_note']}")
    lines.append(f"algorithm    {d['algorithm'] or 'unknown'}"
                 + (f" (device side {d['device_side']})" if d['device_side'] else ''))
    lines.append('topics')
    w = max([len(t['name']) for t in d['topics']] + [5])
    wt = max([len(t['type']) for t in d['topics']] + [4])
    for t in d['topics']:
        lines.append(f"  {t['name']:<{w}}  {t['type']:<{wt}}  {t['count']:>7}  {t['qos']}")
    print('\n'.join(lines))
    if d['summary'] and d['summary'].get('slots'):
        print(format_summary(d['summary'], 'summary (from the recorded /wpmec/metrics)'))
    return 0


def _parse_remap(items: list[str]) -> dict[str, str]:
    out = {}
    for it in items or []:
        if ':=' not in it:
            raise ValueError(f'--remap {it!r}: expected OLD:=NEW, e.g. /wpmec/markers:=/markers')
        old, new = it.split(':=', 1)
        if not old.startswith('/') or not new.startswith('/'):
            raise ValueError(f'--remap {it!r}: both names must be absolute (start with /)')
        out[old] = new
    return out


def _parse_wait(items: list[str]) -> dict[str, int]:
    out = {}
    for it in items or []:
        topic, _, n = it.rpartition('=') if '=' in it else ('*', '', it)
        try:
            k = int(n)
        except ValueError:
            raise ValueError(f'--wait {it!r}: expected N or TOPIC=N') from None
        if k < 0:
            raise ValueError(f'--wait {it!r}: N must be >= 0')
        out[topic or '*'] = k
    return out


def cmd_play(args) -> int:
    opt = PlayOptions(rate=args.rate, topics=args.topics or None, start_slot=args.start_slot,
                      end_slot=args.end_slot, loop=args.loop, remap=_parse_remap(args.remap),
                      clock=not args.no_clock, timing=args.timing, wait=_parse_wait(args.wait),
                      wait_timeout=args.wait_timeout, lockstep=args.lockstep,
                      deadline=args.deadline, resend=args.resend,
                      ack_timeout=args.wait_for_all_acked)
    if opt.rate < 0:
        raise ValueError(f'--rate {opt.rate}: must be >= 0 (0 = as fast as possible)')
    bag = open_bag(args.bag)
    try:
        stats = Player(bag, opt, log=lambda s: print(f'wpmec bag play: {s}', file=sys.stderr)).run()
    except PlayError as exc:
        print(f'wpmec bag play: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('wpmec bag play: interrupted', file=sys.stderr)
        return 130
    print(stats.line())
    return 0



def cmd_compare(args) -> int:
    a, b = load_run(args.a, metrics=True), load_run(args.b, metrics=True)
    for run, which in ((a, 'A'), (b, 'B')):
        if not run.states and not run.uavs:
            raise BagError(f'{run.bag.path} ({which}): no /wpmec/state and no decisions: '
                           f'nothing to compare')
    rows, summary = compare_runs(a, b)
    if args.csv:
        write_csv(Path(args.csv), [r.row() for r in rows])
    if args.json:
        print(json.dumps({'summary': summary, 'slots': [r.row() for r in rows]}, indent=1))
    else:
        print_comparison(rows, summary, all_slots=args.all)
    return 0


def cmd_export(args) -> int:
    run = load_run(args.bag, states=False)
    counts = export_csv(run, Path(args.csv), all_rounds=args.all_rounds)
    for name, n in counts.items():
        print(f'  {Path(args.csv) / name}: {n} rows')
    return 0


# =============================================================================================
# recover


def cmd_recover(args) -> int:
    report = recover_bag(args.bag, args.out, keep_original=not args.delete_original)
    print(report)
    print('  the source was ' + ('complete (closed)' if report.source_complete else
                                 'not closed: its unfinished tail (the chunk in progress) is lost'))
    if not args.out:
        kept = '' if args.delete_original else ' (originals kept as *.orig)'
        print(f'  repaired in place{kept}')
    try:
        d = info_dict(report.out_dir)
        print(f"  readable: {d['message_count']} messages, {d['slots']} slots")
    except BagError as exc:
        print(f'  the recovered bag does not open: {exc}')
        return 1
    return 0


def cmd_whatif(args) -> int:
    src = Path(args.bag).resolve()
    name = src.parent.name if src.name == 'bag' else src.name   # runs/<name>/bag -> <name>
    out = args.out or str(Path('runs') / f'{name}-whatif-{args.algorithm or "same"}')
    try:
        a, b, stats = whatif(args.bag, out, algorithm=args.algorithm or '',
                             device_side=args.device_side or '', model_dir=args.model or '',
                             start_slot=args.start_slot, end_slot=args.end_slot,
                             deadline=args.deadline,
                             log=lambda s: print(f'wpmec bag whatif: {s}', file=sys.stderr))
    except PlayError as exc:
        print(f'wpmec bag whatif: {exc}', file=sys.stderr)
        return 1
    print(stats.line())
    print(f'  recorded the live decisions into {b.bag.path}')
    rows, summary = compare_runs(a, b)
    write_csv(Path(out) / 'compare.csv', [r.row() for r in rows])
    (Path(out) / 'compare.json').write_text(json.dumps(
        {'summary': summary, 'slots': [r.row() for r in rows]}, indent=1))
    print_comparison(rows, summary, all_slots=False)
    print(f"  written {Path(out) / 'compare.csv'}, {Path(out) / 'compare.json'}")
    return 0


# =============================================================================================
# The command line


def _run(func: Callable[[Any], int], args) -> int:
    """One-line errors (exit 2) for bad bags and bad options, never a traceback."""
    try:
        return func(args)
    except BrokenPipeError:   # e.g. `wpmec bag compare A B | head`: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (BagError, ConfigError) as exc:
        print(f'wpmec bag {args.bag_command}: {exc}', file=sys.stderr)
        return EXIT_BAD_BAG
    except (ValueError, OSError, struct.error, UnicodeDecodeError, KeyError) as exc:
        if os.environ.get('WPMEC_DEBUG'):
            raise
        print(f'wpmec bag {args.bag_command}: {type(exc).__name__}: {exc}', file=sys.stderr)
        return EXIT_BAD_BAG


def register(sub, name: str, help: str) -> None:
    """Register ``wpmec bag ...``."""
    b = sub.add_parser(name, help=help,
                       description='What a recorded run holds, and replays of it.',
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog='Bags are rosbag2 (Jazzy, MCAP) directories: runs/<name>/bag.')
    bs = b.add_subparsers(dest='bag_command', required=True)

    def add(name, func, help_, **kw):
        p = bs.add_parser(name, help=help_, description=help_, **kw)
        p.set_defaults(func=lambda args, f=func: _run(f, args))
        return p

    p = add('info', cmd_info, 'duration, slots, topics, scenario, algorithm and run summary')
    p.add_argument('bag', help='bag directory (or a .mcap file)')
    p.add_argument('--json', action='store_true', help='print it as JSON')
    p.add_argument('--scenario', action='store_true', help='print the recorded scenario YAML')

    p = add('play', cmd_play, 'publish the recorded messages, with their timing scaled by --rate')
    p.add_argument('bag')
    p.add_argument('--rate', type=float, default=1.0,
                   help='playback speed: 1 = as recorded, 2 = twice as fast, 0 = as fast as '
                   'possible (default: %(default)s)')
    p.add_argument('--timing', choices=('log', 'sim'), default='log',
                   help="'log': the recorded receive times (ros2 bag play); 'sim': one slot per "
                   "T/rate of wall time, whatever speed the run was recorded at "
                   "(default: %(default)s)")
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    p.add_argument('--start-slot', type=int, metavar='T', help='first slot to play')
    p.add_argument('--end-slot', type=int, metavar='T', help='last slot to play (inclusive)')
    p.add_argument('--loop', action='store_true', help='start over at the end, until Ctrl-C')
    p.add_argument('--remap', action='append', default=[], metavar='OLD:=NEW',
                   help='publish topic OLD as NEW (repeatable)')
    p.add_argument('--no-clock', action='store_true',
                   help='do not publish /clock (default: the recorded /clock, or slot * T '
                   'synthesised at each slot when the bag has none)')
    p.add_argument('--wait', action='append', default=[], metavar='N|TOPIC=N',
                   help='before sending, wait until every played topic (or TOPIC) has N matched '
                   'subscribers, then 0.5 s for their side of the match (repeatable)')
    p.add_argument('--wait-timeout', type=float, default=30.0, metavar='S',
                   help='give up waiting after S seconds (exit 1) (default: %(default)s)')
    p.add_argument('--wait-for-all-acked', type=float, default=0.3, metavar='S',
                   help='at the end, wait up to S seconds for every subscriber to acknowledge '
                   '(Fast DDS acknowledges at its 3 s heartbeat) (default: %(default)s)')
    p.add_argument('--lockstep', action='store_true',
                   help='send slot t+1 only after the final decisions of slot t were published '
                   '(live device_scheduler and policy); ignores --rate')
    p.add_argument('--deadline', type=float, default=5.0, metavar='S',
                   help='--lockstep: longest wait for a slot\'s decisions (default: %(default)s)')
    p.add_argument('--resend', type=float, default=1.0, metavar='S',
                   help='--lockstep: send a slot\'s state again after S seconds without its '
                   'decisions (a node that matched late lost it; the others drop the copy); '
                   '0 = never (default: %(default)s)')

    p = add('compare', cmd_compare, 'per-slot differences of the final decisions of two bags and '
            'the efficiency each gives on the recorded states')
    p.add_argument('a', help='bag A (e.g. the original run)')
    p.add_argument('b', help='bag B (e.g. a what-if replay)')
    p.add_argument('--all', action='store_true', help='list every slot, not only differing ones')
    p.add_argument('--csv', metavar='FILE', help='also write the per-slot table here')
    p.add_argument('--json', action='store_true', help='print summary and table as JSON')

    p = add('export', cmd_export, 'per-slot metrics and final decisions as CSV files')
    p.add_argument('bag')
    p.add_argument('--csv', required=True, metavar='DIR',
                   help='directory for metrics.csv, decisions_devices.csv, decisions_uavs.csv')
    p.add_argument('--all-rounds', action='store_true',
                   help='every alternation round, not only the applied one')

    p = add('recover', cmd_recover, 'rebuild a bag whose recorder was killed (every completed '
            'chunk)')
    p.add_argument('bag')
    p.add_argument('--out', metavar='DIR', help='write the recovered bag here (default: repair '
                   'in place, keeping the originals as *.orig)')
    p.add_argument('--delete-original', action='store_true',
                   help='in place: delete the damaged originals instead of keeping *.orig')

    p = add('whatif', cmd_whatif, "replay the recorded states into a live device_scheduler and "
            "policy, record their decisions into a new bag and compare it with this one")
    p.add_argument('bag')
    p.add_argument('--algorithm', choices=algorithm_names(),
                   help="UAV policy of the live nodes (default: the bag's)")
    p.add_argument('--device-side', choices=DEVICE_SIDES,
                   help="device-side algorithm (default: the bag's)")
    p.add_argument('--model', metavar='DIR', help='model directory of a learned algorithm')
    p.add_argument('--out', metavar='DIR',
                   help='output: DIR/bag, DIR/compare.csv, DIR/compare.json and node logs '
                   '(default: runs/<name>-whatif-<algorithm> for runs/<name>/bag)')
    p.add_argument('--start-slot', type=int, metavar='T')
    p.add_argument('--end-slot', type=int, metavar='T')
    p.add_argument('--deadline', type=float, default=5.0, metavar='S',
                   help="longest wait for a slot's decisions (default: %(default)s)")

