#!/usr/bin/env python3
"""Self-check of pin_ref.py against values worked out by hand.

Runs pin_ref.py as a subprocess (as the project's tests do) on a single
pendulum written to a temporary URDF and on test_urdf/two_revolute.urdf.
Prints one line per check and a closing 'N passed, N failed'; exits 1 on
any failure.
"""
import json
import math
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
CHAIN = os.path.join(HERE, "test_urdf", "two_revolute.urdf")

# Single pendulum: revolute about y at the origin, mass m hanging at (0,0,-l).
M, L, IYY = 2.0, 0.5, 0.01
PENDULUM = f"""<?xml version="1.0"?>
<robot name="pendulum">
  <link name="base"/>
  <link name="bob">
    <inertial><origin xyz="0 0 -{L}"/><mass value="{M}"/>
      <inertia ixx="{IYY}" ixy="0" ixz="0" iyy="{IYY}" iyz="0" izz="{IYY}"/></inertial>
  </link>
  <joint name="hinge" type="revolute">
    <parent link="base"/><child link="bob"/><origin xyz="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-4" upper="4" effort="100" velocity="10"/>
  </joint>
</robot>
"""


def main():
    passed = failed = 0

    def check(name, ok, detail=""):
        nonlocal passed, failed
        passed, failed = passed + bool(ok), failed + (not ok)
        print(f"{'ok  ' if ok else 'FAIL'} {name} {detail}")

    def close(a, b, tol=1e-9):
        return abs(a - b) <= tol * max(1.0, abs(b))

    with tempfile.TemporaryDirectory() as tmp:
        pend = os.path.join(tmp, "pendulum.urdf")
        with open(pend, "w") as f:
            f.write(PENDULUM)
        proc = subprocess.Popen([sys.executable, os.path.join(HERE, "pin_ref.py")],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

        def ask(**req):
            proc.stdin.write(json.dumps(req) + "\n")
            proc.stdin.flush()
            return json.loads(proc.stdout.readline())

        # tau = (Iyy + m l^2) a + m g l sin(q); velocity adds nothing for one fixed axis.
        g = 9.81
        for q, v, a in [(0.0, 0.0, 0.0), (0.7, 0.0, 0.0), (1.2, 3.0, -2.0), (-2.5, -1.0, 4.0)]:
            want = (IYY + M * L * L) * a + M * g * L * math.sin(q)
            got = ask(cmd="rnea", urdf=pend, q=[q], v=[v], a=[a])["tau"][0]
            check(f"pendulum rnea q={q} v={v} a={a}", close(got, want), f"got {got:.12g} want {want:.12g}")
        q = 0.7
        got = ask(cmd="aba", urdf=pend, q=[q], v=[1.0], tau=[0.0])["a"][0]
        want = -M * g * L * math.sin(q) / (IYY + M * L * L)
        check("pendulum aba free swing", close(got, want), f"got {got:.12g} want {want:.12g}")
        got = ask(cmd="rnea", urdf=pend, q=[math.pi / 2], v=[0], a=[0], gravity=[0, 0, -1.62])["tau"][0]
        check("pendulum rnea custom gravity", close(got, M * 1.62 * L), f"got {got:.12g}")
        e = ask(cmd="energy", urdf=pend, q=[0.0], v=[2.0])
        check("pendulum energy", close(e["kinetic"], 0.5 * (IYY + M * L * L) * 4.0)
              and close(e["potential"], -M * g * L), json.dumps(e))

        # Four-joint chain (z, y, z, y; 1 kg cylinders, 0.3 m, COM at 0.15).
        r = ask(cmd="rnea", urdf=CHAIN, q=[0, math.pi / 2, 0, 0], v=[0] * 4, a=[0] * 4)
        want = [0.0, -g * (0.15 + 0.45 + 0.75), 0.0, -g * 0.15]
        check("chain rnea horizontal", all(close(x, y) for x, y in zip(r["tau"], want)), str(r["tau"]))
        check("chain joint order", r["joint_names"] == ["joint1", "joint2", "joint3", "joint4"]
              and r["nq"] == 4 and r["nv"] == 4)
        fk = ask(cmd="fk", urdf=CHAIN, q=[0, math.pi / 2, 0, 0], frames=["link4"])["frames"]["link4"]
        check("chain fk link4 origin", close(fk[0][3], 0.6) and close(fk[2][3], 0.3, 1e-9)
              and close(fk[0][2], 1.0), str([row[3] for row in fk]))
        j = ask(cmd="frame_jacobian", urdf=CHAIN, q=[0] * 4, frame="link4")["J"]
        check("chain jacobian column 2", close(j[0][1], 0.6) and close(j[4][1], 1.0)
              and close(j[5][0], 1.0), str([row[1] for row in j]))
        # KE for joint2 at 1 rad/s: sum of Iyy + m d^2 over links 2..4 (d = 0.15, 0.45, 0.75).
        e = ask(cmd="energy", urdf=CHAIN, q=[0] * 4, v=[0, 1, 0, 0])
        ke = 0.5 * sum(0.0079 + d * d for d in (0.15, 0.45, 0.75))
        check("chain energy", close(e["kinetic"], ke) and close(e["potential"], g * 2.4), json.dumps(e))

        # Consistency: rnea = M a + rnea(q, v, 0); aba inverts rnea; gravity = rnea(q, 0, 0).
        q, v, a = [0.3, -0.8, 1.1, 0.4], [0.5, -0.2, 0.9, -1.3], [1.0, 2.0, -0.5, 0.25]
        tau = ask(cmd="rnea", urdf=CHAIN, q=q, v=v, a=a)["tau"]
        nle = ask(cmd="rnea", urdf=CHAIN, q=q, v=v, a=[0] * 4)["tau"]
        mm = ask(cmd="crba", urdf=CHAIN, q=q)["M"]
        ma = [sum(mm[i][k] * a[k] for k in range(4)) + nle[i] for i in range(4)]
        check("chain rnea = M a + h", all(close(x, y) for x, y in zip(tau, ma)))
        check("chain M symmetric", all(mm[i][k] == mm[k][i] for i in range(4) for k in range(4)))
        back = ask(cmd="aba", urdf=CHAIN, q=q, v=v, tau=tau)["a"]
        check("chain aba inverts rnea", all(close(x, y, 1e-8) for x, y in zip(back, a)))
        gg = ask(cmd="gravity", urdf=CHAIN, q=q)["g"]
        g0 = ask(cmd="rnea", urdf=CHAIN, q=q, v=[0] * 4, a=[0] * 4)["tau"]
        check("chain gravity = rnea(q,0,0)", all(close(x, y) for x, y in zip(gg, g0)))

        # Errors come back on their own line, and the process keeps going.
        check("error: bad size", "error" in ask(cmd="rnea", urdf=CHAIN, q=[0], v=[0], a=[0]))
        check("error: unknown frame", "error" in ask(cmd="fk", urdf=CHAIN, q=[0] * 4, frames=["x"]))
        check("error: missing file", "error" in ask(cmd="crba", urdf=os.path.join(tmp, "no.urdf"), q=[0]))
        proc.stdin.write("this is not json\n")
        proc.stdin.flush()
        check("error: bad json", "error" in json.loads(proc.stdout.readline()))
        check("id echoed", ask(cmd="info", urdf=CHAIN, id="r1").get("id") == "r1")
        proc.stdin.close()
        proc.wait(timeout=30)
        check("clean exit", proc.returncode == 0)

    print(f"{passed} passed, {failed} failed")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
