"""Live frame sources: video files, V4L2 devices, network streams, folders of images and ROS bags, as one iterator of
:class:`Frame` (uint8 RGB ``(H, W, 3)`` with its stream time).

Every source is read by a reader thread (opening, demuxing, decoding, colour conversion) that hands frames to the
consumer through a small channel:

- **files, folders, bags** (``realtime=False``): nothing is dropped. By default (``read_ahead=0``) the reader
  decodes a frame when the consumer asks for it, so decoding never competes with the consumer for the cores
  (the live loop's latency on a 2-core CPU); ``read_ahead=K`` decodes up to ``K`` frames ahead into a queue
  (throughput when the consumer is slower than the decoder and cores are free).
- **files, folders, bags** (``realtime=True``): the reader paces the frames on the wall clock (it sleeps until a
  frame is due: first frame at the consumer's first ``next()``, then at its stream time after it) and releases
  each into a one-frame slot. A frame still in the slot when the next one is due (the consumer is behind by more
  than one frame period) is replaced by it and counted in :attr:`FrameSource.dropped`: a slow consumer always gets
  the newest due frame and never falls further behind, as with a camera.
- **devices, URLs** (live already, never paced): the same one-frame slot: a slow consumer gets the newest frame,
  the older ones are counted as dropped.

A source that stops producing frames for ``stall_timeout_s`` (the reader waits that long for one frame from the
underlying stream; pacing waits and waits for the consumer do not count) ends the iteration with
:attr:`FrameSource.stalled` set. A stream that ends, or fails to decode part-way, ends it cleanly after the frames
so far (:attr:`FrameSource.error` says why a damaged one ended early). Opening errors (missing file, folder or
device, unreachable host, unknown scheme, a bag without the topic, an unsupported encoding, no decodable first
frame) are raised by :func:`open_source` itself, as one-line typed errors.

Each :class:`Frame` carries two ``time.perf_counter()`` stamps: ``arrived_at``, when its encoded frame was received
(the demuxing of its packet for a file, a device or a stream, the reading of a bag message, the start of reading a
folder's image), taken before it is decoded, and ``decoded_at``, once it is decoded to RGB. The live loop's
``latency_ms`` runs from the first (``docs/live.md``).

One module per kind of source, each a producer run by the shared machinery of :mod:`.base`:

- :mod:`.file` (video files), :mod:`.device` (V4L2), :mod:`.stream` (network URLs), all three decoded by PyAV
  (:mod:`._pyav`);
- :mod:`.folder` (images, OpenCV); :mod:`.bag` (ROS 1 / ROS 2 bags, rosbags; :func:`ros_image_to_rgb`);
- :mod:`.base`: :class:`Frame`, the reader thread and its hand-over, :class:`FrameSource` (and
  :meth:`FrameSource.from_iterable` for frames in memory); :mod:`.open`: :func:`open_source`, which picks the kind.
"""

from .bag import ROS_IMAGE_ENCODINGS, ROS_IMAGE_TYPES, ros_image_to_rgb
from .base import DEFAULT_FOLDER_FPS, IMAGE_SUFFIXES, READ_AHEAD, URL_SCHEMES, Frame, FrameSource
from .open import open_source

__all__ = ["Frame", "FrameSource", "open_source", "IMAGE_SUFFIXES", "URL_SCHEMES", "ROS_IMAGE_ENCODINGS",
           "READ_AHEAD", "DEFAULT_FOLDER_FPS", "ROS_IMAGE_TYPES", "ros_image_to_rgb"]
