"""Stereo camera drivers behind :class:`pogs_bt.perception.cameras.Camera`, and the
calibration files they read (:mod:`.calibration`): ``uvc_stereo`` (:mod:`.uvc_stereo`,
a side-by-side stereo camera such as a ZED without its SDK), ``zed`` (:mod:`.zed`, the
ZED SDK) and ``realsense`` (:mod:`.realsense`, an Intel RealSense D4xx); the last two
share :mod:`.latest`."""
