"""Command-line client of /perturb: displaces a robot of a running simulation.

usage: perturb ROBOT DX DY [DTHETA] [--timeout S]
Prints the simulator's reply; exits 0 if the robot was displaced, 1 if the request was
rejected, 2 on bad arguments and 3 if no simulator answered within the timeout.
"""

from __future__ import annotations

import argparse
import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from formation_msgs.srv import Perturb


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='perturb.sh', description='Displace a simulated robot.')
    parser.add_argument('robot', type=int, help='robot id, 1..n')
    parser.add_argument('dx', type=float, help='displacement along x [m; world frame]')
    parser.add_argument('dy', type=float, help='displacement along y [m; world frame]')
    parser.add_argument('dtheta', type=float, nargs='?', default=0.0, help='heading change [rad]')
    parser.add_argument('--timeout', type=float, default=10.0, help='wait for the service [s]')
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = _parse(sys.argv[1:] if argv is None else argv)
    if args.robot < 0:
        print(f'perturb: ROBOT={args.robot} must be a robot id (1..n)', file=sys.stderr)
        sys.exit(2)
    rclpy.init()
    node = rclpy.create_node('perturb_client')
    code = 3
    try:
        client = node.create_client(Perturb, '/perturb')
        if not client.wait_for_service(timeout_sec=args.timeout):
            print(f'perturb: no /perturb service within {args.timeout:g} s', file=sys.stderr)
        else:
            request = Perturb.Request(
                robot_id=args.robot, dx=args.dx, dy=args.dy, dtheta=args.dtheta
            )
            future = client.call_async(request)
            rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
            reply = future.result()
            if reply is None:
                print(f'perturb: no reply within {args.timeout:g} s', file=sys.stderr)
            else:
                print(f'success={reply.success} message={reply.message!r}')
                if reply.success:
                    print(
                        f'pose x={reply.x:.6f} y={reply.y:.6f} theta={reply.theta:.6f} '
                        f't={reply.time:.3f}'
                    )
                code = 0 if reply.success else 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == '__main__':
    main()
