#!/usr/bin/env python3
"""Ask a running `flatland serve` for a plan from Python.

Uses only the zenoh Python binding (`eclipse-zenoh`) and the protobuf module
generated from proto/flatland.proto (`flatland_pb2.py`, beside this file):

    pip install -r examples/python/requirements.txt
    flatland serve &                        # listens on tcp/127.0.0.1:7447
    python3 examples/python/plan.py         # Figure 9's three-bat, printed as JSON
    python3 examples/python/plan.py --system hopper   # a 3-hop hopper plan

Regenerate flatland_pb2.py after changing the schema:

    pip install grpcio-tools
    python3 -m grpc_tools.protoc -I proto --python_out=examples/python proto/flatland.proto
"""

import argparse
import json
import sys
import time

import zenoh

import flatland_pb2 as pb


def state(values):
    x, y, phi, xd, yd, phid = values
    return pb.DiskState(x=x, y=y, phi=phi, xd=xd, yd=yd, phid=phid)


def open_session(endpoint):
    """A peer session that dials `endpoint` only (multicast scouting off)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return zenoh.open(conf)


def wait_for_planner(session, prefix, timeout):
    """Wait until a planner's liveliness token is visible."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for reply in session.liveliness().get(f"{prefix}/planner/alive/*", timeout=0.5):
            if reply.ok is not None:
                return str(reply.ok.key_expr).rsplit("/", 1)[-1]
        time.sleep(0.05)
    raise TimeoutError("no planner on the network")


def plan(session, prefix, request, timeout):
    """Send one PlanRequest; return the Plan or raise on a PlanError."""
    payload = request.SerializeToString()
    # No consolidation: zenoh's default holds the reply back until the
    # planner has closed the query; the first answer is all this needs.
    replies = session.get(
        f"{prefix}/planner/plan",
        payload=payload,
        timeout=timeout,
        consolidation=zenoh.ConsolidationMode.NONE,
    )
    for reply in replies:
        if reply.ok is None:
            continue
        answer = pb.PlanReply()
        answer.ParseFromString(reply.ok.payload.to_bytes())
        if answer.HasField("error"):
            code = pb.PlanError.Code.Name(answer.error.code)
            raise RuntimeError(f"{code}: {answer.error.message}")
        return answer.plan
    raise TimeoutError("no reply")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="planner endpoint")
    ap.add_argument("--prefix", default="flatland")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds")
    ap.add_argument("--state", default="40,40,0,5,20,10", help="x,y,phi,xd,yd,phid")
    ap.add_argument("--goal", default="35,35,0,0,0,2")
    ap.add_argument("--bats", type=int, default=3)
    ap.add_argument("--system", default="disk", choices=["disk", "hopper"])
    ap.add_argument("--hops", type=int, default=3, help="hopper: number of hops")
    args = ap.parse_args()
    if args.system == "hopper":
        return hopper(args)

    with open_session(args.connect) as session:
        planner = wait_for_planner(session, args.prefix, args.timeout)
        request = pb.PlanRequest(
            request_id=1,
            bats=args.bats,
            method=pb.METHOD_FAST,
            state=state([float(v) for v in args.state.split(",")]),
            goal=state([float(v) for v in args.goal.split(",")]),
            deadline_us=int(args.timeout * 1e6),
        )
        p = plan(session, args.prefix, request, args.timeout)
        print(
            json.dumps(
                {
                    "planner": planner,
                    "controls": list(p.controls),
                    "objective": p.objective,
                    "exact": p.exact,
                    "feasible": p.feasible,
                    "bats": [
                        {"time": b.time, "theta": b.theta, "theta_dot": b.theta_dot,
                         "mode": pb.ContactMode.Name(b.mode)}
                        for b in p.impacts
                    ],
                    "final_state": [p.final_state.x, p.final_state.y, p.final_state.phi,
                                    p.final_state.xd, p.final_state.yd, p.final_state.phid],
                    "solve_us": p.solve_us,
                }
            )
        )
    return 0


def hopper(args):
    """A hopper plan: from an apex at (0, 30) moving at 10 cm/s, three hops
    on stepping stones to an apex at (30, 28) moving at 5 cm/s."""
    with open_session(args.connect) as session:
        planner = wait_for_planner(session, args.prefix, args.timeout)
        request = pb.PlanRequest(
            request_id=2,
            system=pb.SYSTEM_HOPPER,
            state=state([0, 30, 0, 10, 0, 0]),
            goal=state([20, 28, 0, 5, 0, 0]),
            deadline_us=int(args.timeout * 1e6),
            hopper=pb.HopperProblem(
                hops=args.hops,
                # Flat ground below x = 30 (no left edge), a raised stone after.
                terrain=[pb.Stone(x_right=30.0, top=0.0),
                         pb.Stone(x_left=32.0, x_right=40.0, top=2.0)],
            ),
        )
        p = plan(session, args.prefix, request, args.timeout)
        print(
            json.dumps(
                {
                    "planner": planner,
                    "system": pb.System.Name(p.system),
                    "controls": list(p.controls),
                    "objective": p.objective,
                    "exact": p.exact,
                    "feasible": p.feasible,
                    "hops": [
                        {"time": h.time, "alpha": h.alpha, "restitution": h.restitution,
                         "foot_x": h.foot_x, "stone": h.stone}
                        for h in p.hops
                    ],
                    "apex": [p.apex.x, p.apex.y, p.apex.phi, p.apex.xd, p.apex.yd, p.apex.phid],
                    "solve_us": p.solve_us,
                }
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
