"""Stereo camera drivers behind :class:`pogs_bt.perception.cameras.Camera`, and the
calibration files they read (:mod:`.calibration`): ``uvc_stereo`` (:mod:`.uvc_stereo`)."""
