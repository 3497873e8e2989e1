"""A stand-in for your own SLAM, to show how `bindsim regress` runs one: dead reckoning.

usage: dead_reckoning.py CORPUS OUT

Reads the scenario's drive (a bindsim corpus) with the official MCAP reader, takes the wheel
odometry as the trajectory (robot base, TUM) and lays every LiDAR scan into an occupancy grid
at its odometry pose (ROS map_server PGM + YAML). A real SLAM would correct the odometry with
the scans; this one does not, so its APE is the odometry's drift. Needs
`pip install mcap mcap-protobuf-support`.
"""

import math
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

RESOLUTION_M = 0.05
# The LiDAR's mount on the base (bindsim's robot: 10 cm ahead of the centre); a corpus also
# records it on /tf at each sequence start.
LIDAR_X_M = 0.10


def yaw(q):
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def main():
    corpus, out = Path(sys.argv[1]), Path(sys.argv[2])
    odometry, scans = {}, []
    for shard in sorted(corpus.glob("shard-*.mcap")):
        with open(shard, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages(topics=["/odometry/pose", "/lidar/scan"]):
                if channel.topic == "/odometry/pose":
                    p = decoded.pose
                    odometry[message.log_time] = (p.position.x, p.position.y, yaw(p.orientation))
                else:
                    scans.append((message.log_time, decoded.start_angle, decoded.end_angle, list(decoded.ranges)))
    if not odometry:
        sys.exit("no /odometry/pose in the corpus")
    stamps = sorted(odometry)
    with open(out / "trajectory.tum", "w") as f:
        f.write("# t x y z qx qy qz qw\n")
        for t in stamps:
            x, y, th = odometry[t]
            f.write(f"{t // 10**9}.{t % 10**9:09d} {x:.6f} {y:.6f} 0 0 0 {math.sin(th / 2):.9f} {math.cos(th / 2):.9f}\n")

    # Scan endpoints at the odometry pose logged with each scan.
    hits = set()
    for t, start, end, ranges in scans:
        if t not in odometry or len(ranges) < 2:
            continue
        x, y, th = odometry[t]
        sx, sy = x + LIDAR_X_M * math.cos(th), y + LIDAR_X_M * math.sin(th)
        step = (end - start) / (len(ranges) - 1)
        for k, r in enumerate(ranges):
            if math.isfinite(r) and 0.05 < r < 20.0:
                a = th + start + k * step
                hits.add((math.floor((sx + r * math.cos(a)) / RESOLUTION_M), math.floor((sy + r * math.sin(a)) / RESOLUTION_M)))
    if not hits:
        sys.exit("no LiDAR returns to map")
    i0, j0 = min(i for i, _ in hits), min(j for _, j in hits)
    width, height = max(i for i, _ in hits) - i0 + 1, max(j for _, j in hits) - j0 + 1
    pixels = bytearray([205]) * (width * height)  # unknown
    for i, j in hits:
        pixels[(height - 1 - (j - j0)) * width + (i - i0)] = 0  # occupied; row 0 at the top
    (out / "map.pgm").write_bytes(f"P5\n{width} {height}\n255\n".encode() + bytes(pixels))
    (out / "map.yaml").write_text(
        f"image: map.pgm\nresolution: {RESOLUTION_M}\norigin: [{i0 * RESOLUTION_M}, {j0 * RESOLUTION_M}, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    print(f"{len(stamps)} poses, {len(scans)} scans, {len(hits)} occupied cells")


if __name__ == "__main__":
    main()
