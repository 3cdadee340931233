"""A Zenoh client that drives a running allocator node on 127.0.0.1: send a
trajectory, switch the mode, print the node's state (docs/service.md, "A Python client").

    pcv serve configs/paper.toml --listen tcp/127.0.0.1:7447 &
    pcv plant configs/paper.toml --connect tcp/127.0.0.1:7447 --duration 30 &
    python examples/zenoh_client.py --connect tcp/127.0.0.1:7447 --vehicle pcv-1

Every session is loopback only (``loopback_config``); decoding raises only
``allocator.errors.MessageError``.
"""

import argparse
import queue

from allocator import wire
from allocator.control.trajectory import Line, Trajectory
from allocator.service.zenoh_config import loopback_config, open_session
from allocator.wire.keys import vehicle_keys

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the node's endpoint")
parser.add_argument("--vehicle", default="pcv-1", help="its vehicle id (pcv serve --vehicle)")
parser.add_argument(
    "--states",
    type=int,
    default=10,
    help="how many state messages to print (the newest state of each)",
)
parser.add_argument(
    "--timeout", type=float, default=10.0, help="seconds to wait for the mode reply, and each state"
)
args = parser.parse_args()

keys = vehicle_keys(args.vehicle)
states: queue.SimpleQueue[bytes] = queue.SimpleQueue()
with open_session(loopback_config(connect=[args.connect])) as session:
    # the callback only enqueues; the work is done below
    subscriber = session.declare_subscriber(keys.state, lambda s: states.put(s.payload.to_bytes()))

    # a new trajectory: 0.2 m/s along x for 5 s, from the next frame on
    # (the Python API takes radians: direction; config files take degrees: direction_deg)
    line = Trajectory([Line(duration=5.0, speed=0.2, direction=0.0, ramp=1.0)], (0.0, 0.0, 0.0))
    update = wire.TrajectoryUpdate.from_trajectory(line)
    session.put(keys.trajectory, wire.encode("trajectory", update))

    # switch to the QP mode; the reply says what is in effect
    request = wire.encode("mode_request", wire.ModeRequest(mode="qp"))
    for reply in session.get(keys.mode, timeout=args.timeout, payload=request):
        answer = wire.decode("mode_reply", reply.ok.payload.to_bytes())
        print("accepted" if answer.accepted else answer.reason, answer.mode, answer.solver)

    for _ in range(args.states):
        # a message holds the states of [service] state_batch periods, oldest first
        state = wire.decode("allocator_states", states.get(timeout=args.timeout)).states[-1]
        x, y, psi = state.pose
        print(
            f"seq {state.frame_seq}  pose ({x:.3f}, {y:.3f})  mode {state.mode}  "
            f"slip_1 {state.slip[0]:+.3f}  {state.status}"
        )
    subscriber.undeclare()
