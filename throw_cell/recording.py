"""A recording: one open rosbag2 bag (MCAP) with its connections and counts, and what it
could not write. ROS-free: the recorder node takes the messages, this writes them.

A write that fails (a full disk) is kept, with the count of what was lost from then on:
nothing more is written, so that what is on disk stays readable (`throw-cell recover`
turns a bag without metadata.yaml into a complete one), and the recording says it is
incomplete and why (`problem`), which `StopRecording` answers.
"""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path

from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer

from throw_cell.bag import cell_typestore, connection_definition


class Recording:
    """One open bag: its writer, connections, counts and what it could not write."""

    def __init__(self, path: Path, topics: list[str]) -> None:
        self.path, self.topics = path, topics
        self.start_ns = time.time_ns()  # the clock of source_timestamp, the publisher's
        self.typestore = cell_typestore()
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections: dict = {}
        self.counts: dict[str, int] = {}
        self.heard: set[str] = set()  # topics with a message published after the start
        self.last_message = time.monotonic()
        self.lost = 0  # messages taken but not written
        self.failure = ""  # the first write, flush or close that failed, and why
        self.lock = threading.Lock()

    @property
    def complete(self) -> bool:
        """Everything taken is in the bag, and the bag is closed (or open) intact."""
        return not self.failure

    def fail(self, action: str, error: Exception) -> None:
        """Keep the first failure; later ones follow from it (a full disk stays full)."""
        if not self.failure:
            reason = error.strerror if isinstance(error, OSError) and error.strerror else error
            self.failure = f"{action} failed: {reason}"

    def problem(self) -> str:
        """What the bag lacks, for a stop's answer and the log; empty when complete."""
        if self.complete:
            return ""
        lost = f"{self.lost} messages not written, " if self.lost else ""
        return (f"bag incomplete: {lost}{self.failure}; what was written before it is "
                "readable (throw-cell recover BAG, if it has no metadata.yaml)")

    def add(self, topic: str, msgtype: str, offered: list[Qos]) -> None:
        with self.lock:
            self.connections[topic] = self.writer.add_connection(
                topic, msgtype, typestore=self.typestore, offered_qos_profiles=offered,
                **connection_definition(self.typestore, msgtype))
            self.counts[topic] = 0

    def write(self, topic: str, messages: list[tuple[int, bytes, int]]) -> int:
        """A topic's messages as taken: (receive time, CDR bytes, publish time) [ns]; how
        many the bag could not take. After a failed write (a full disk) nothing more is
        written, so that what is on disk stays readable: the rest is counted as lost,
        and the first failure is kept (`failure`)."""
        with self.lock:
            if self.writer is None or not self.complete:  # the storage failed: it is left
                self.lost += len(messages)                # as it was, readable
                return len(messages)
            self.last_message = time.monotonic()  # a stop waits for quiet
            if max(published for _, _, published in messages) >= self.start_ns:
                self.heard.add(topic)  # not only latched samples
            connection, write = self.connections[topic], self.writer.write
            for written, (timestamp_ns, data, _) in enumerate(messages):
                try:
                    write(connection, timestamp_ns, data)
                except Exception as error:  # this one and the rest are lost
                    self.fail(f"writing {topic}", error)
                    self.lost += len(messages) - written
                    return len(messages) - written
                self.counts[topic] += 1
            return 0

    def flush(self) -> None:
        """Put what is written so far on disk as a complete MCAP chunk.

        rosbags keeps up to 1 MiB of messages in memory before it writes a chunk; a
        recorder killed with SIGKILL would lose them. Flushed chunks stay readable
        (see throw_cell.bag.recover) although the file has no summary.
        """
        with self.lock:
            if self.writer is None or not self.complete:
                return  # after a failure the chunk may be half written: leave the file
            storage = self.writer.storage  # rosbags' McapWriter: no public flush
            try:
                if storage.chunk.bio.tell():
                    storage.close_chunk()
                storage.bio.flush()
            except Exception as error:
                self.fail("writing to disk", error)

    def close(self) -> int:
        """Close the bag (its summary, metadata.yaml); the messages written."""
        with self.lock:
            if self.writer is not None:
                if self.complete:
                    try:
                        self.writer.close()
                    except Exception as error:
                        self.fail("closing the bag", error)
                if not self.complete:  # no summary, no metadata.yaml: recover reads the rest
                    with contextlib.suppress(OSError):  # its buffer cannot go to disk either
                        self.writer.storage.bio.close()
                self.writer = None
            return sum(self.counts.values())
