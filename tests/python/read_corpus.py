"""Reads every message of a bindsim corpus with the official MCAP Python reader.

Usage: python3 read_corpus.py CORPUS_DIR

Decodes each message through its embedded protobuf schema (mcap-protobuf-support), checks
the schema names are the Foxglove well-known ones, and that the per-topic counts match the
manifest. Prints one JSON line with the counts; exits 1 on any mismatch.
"""

import json
import math
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

EXPECTED_SCHEMAS = {
    "/lidar/scan": "foxglove.LaserScan",
    "/lidar/heatmap": "foxglove.RawImage",
    "/radar/heatmap": "foxglove.RawImage",
    "/sonar/heatmap": "foxglove.RawImage",
    "/pairing": "bindsim.Pairing",
    "/ground_truth/pose": "foxglove.PoseInFrame",
    "/odometry/pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
}
HEATMAPS = {"/lidar/heatmap": "lidar", "/radar/heatmap": "radar", "/sonar/heatmap": "sonar"}


class JsonDecoderFactory:
    """Decodes JSON channels (the /pairing records)."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding == "json":
            return lambda data: json.loads(data)
        return None


def fail(message):
    print(f"error: {message}", file=sys.stderr)
    sys.exit(1)


def main():
    root = Path(sys.argv[1])
    manifest = json.loads((root / "manifest.json").read_text())
    grid = manifest["grid"]
    counts = {}
    frames = {}
    total_samples = 0
    for shard in manifest["shards"]:
        path = root / shard["file"]
        scans = 0
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                want = EXPECTED_SCHEMAS.get(channel.topic)
                if want is None:
                    fail(f"{path}: unexpected topic {channel.topic}")
                if schema.name != want:
                    fail(f"{path}: {channel.topic} has schema {schema.name}, expected {want}")
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                if channel.topic == "/lidar/scan":
                    scans += 1
                    if len(decoded.ranges) != 1081:
                        fail(f"{path}: scan with {len(decoded.ranges)} beams")
                    finite = [r for r in decoded.ranges if math.isfinite(r)]
                    if not finite or not all(0.06 <= r <= 20.0 for r in finite):
                        fail(f"{path}: scan ranges out of 0.06-20 m")
                elif channel.topic in HEATMAPS:
                    if decoded.encoding != "mono8" or decoded.width != grid["azimuth_bins"] \
                            or decoded.height != grid["range_bins"] \
                            or len(decoded.data) != decoded.width * decoded.height:
                        fail(f"{path}: heatmap {decoded.width}x{decoded.height} {decoded.encoding}")
                elif channel.topic in ("/ground_truth/pose", "/odometry/pose"):
                    q = decoded.pose.orientation
                    if abs(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w - 1.0) > 1e-9:
                        fail(f"{path}: non-unit quaternion")
                elif channel.topic == "/pairing":
                    if decoded["anchor"] not in ("lidar", "radar", "sonar") or \
                            message.log_time != decoded["frames_ns"][decoded["anchor"]]:
                        fail(f"{path}: pairing record not at its anchor's time")
                    period = {"lidar": 25_000_000, "radar": 33_333_333, "sonar": 100_000_000}
                    for m, skew in decoded["skew_ns"].items():
                        if abs(skew) > period[m] // 2 + 1:
                            fail(f"{path}: {m} skew {skew} ns exceeds half its period")
                if channel.topic != "/pairing":
                    stamp = decoded.timestamp
                    if message.log_time != stamp.seconds * 10**9 + stamp.nanos:
                        fail(f"{path}: {channel.topic} log time differs from its timestamp")
        if scans != shard["frames"].get("lidar", 0):
            fail(f"{path}: {scans} scans, manifest says {shard['frames']}")
        total_samples += shard["samples"]
        for topic, m in HEATMAPS.items():
            frames[m] = frames.get(m, 0) + shard["frames"].get(m, 0)
    if total_samples != manifest["samples"]:
        fail(f"{total_samples} samples, manifest says {manifest['samples']}")
    for topic, m in HEATMAPS.items():
        if counts.get(topic, 0) != frames.get(m, 0):
            fail(f"{topic}: {counts.get(topic, 0)} messages, manifest says {frames.get(m, 0)} frames")
    if counts.get("/lidar/scan", 0) != frames.get("lidar", 0):
        fail("scan count differs from the LiDAR frame count")
    listed = {t["topic"] for t in manifest["topics"]}
    if listed != set(counts):
        fail(f"topics {sorted(counts)} differ from the manifest's {sorted(listed)}")
    print(json.dumps({"samples": total_samples, "messages": counts}, sort_keys=True))


if __name__ == "__main__":
    main()
