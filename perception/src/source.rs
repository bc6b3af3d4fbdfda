//! Camera sources other than iceoryx2: image files, video files and V4L2 cameras through
//! OpenCV's `VideoCapture`, plus the 16-bit depth PNG reader used by `rodyman perceive`.
//!
//! Every reader checks what it got (size, channels, bit depth) and names the file in its error,
//! so a wrong file is one clear line, not a panic deep in the pipeline.

use opencv::core::{Mat, CV_16UC1, CV_8UC1, CV_8UC3};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc, videoio};

/// Errors reading a source.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The file does not exist or cannot be decoded.
    #[error("cannot read image `{0}` (missing, unreadable or not an image)")]
    Unreadable(String),
    /// The file decodes to an unexpected format.
    #[error("`{path}`: {what}")]
    Format {
        /// File.
        path: String,
        /// What is wrong.
        what: String,
    },
    /// A video file or camera that cannot be opened.
    #[error("cannot open {0}")]
    CannotOpen(String),
    /// A source string that names no known source.
    #[error("unknown source `{0}`: use iceoryx2, file:PATH, video:PATH or v4l2:/dev/videoN")]
    UnknownSource(String),
    /// OpenCV failed.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// A colour frame owned by the reader, BGR as OpenCV decodes it.
#[derive(Debug, Clone)]
pub struct OwnedFrame {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Interleaved BGR.
    pub bgr: Vec<u8>,
}

/// Where frames come from (the `--source` of the `perception` process).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceSpec {
    /// `RgbdFrame` messages on iceoryx2 (the simulated camera / dough plant).
    Iceoryx2,
    /// One image file, repeated at the camera rate.
    File(String),
    /// A video file, frame by frame.
    Video(String),
    /// A V4L2 camera device.
    V4l2(String),
}

impl std::str::FromStr for SourceSpec {
    type Err = SourceError;
    fn from_str(s: &str) -> Result<Self, SourceError> {
        if s == "iceoryx2" {
            return Ok(SourceSpec::Iceoryx2);
        }
        let nonempty = |p: &str| -> Result<String, SourceError> {
            if p.is_empty() {
                Err(SourceError::UnknownSource(s.to_string()))
            } else {
                Ok(p.to_string())
            }
        };
        if let Some(p) = s.strip_prefix("file:") {
            return Ok(SourceSpec::File(nonempty(p)?));
        }
        if let Some(p) = s.strip_prefix("video:") {
            return Ok(SourceSpec::Video(nonempty(p)?));
        }
        if let Some(p) = s.strip_prefix("v4l2:") {
            return Ok(SourceSpec::V4l2(nonempty(p)?));
        }
        Err(SourceError::UnknownSource(s.to_string()))
    }
}

fn mat_to_frame(m: &Mat, path: &str) -> Result<OwnedFrame, SourceError> {
    let bgr = match m.typ() {
        t if t == CV_8UC3 => m.clone(),
        t if t == CV_8UC1 => {
            let mut o = Mat::default();
            imgproc::cvt_color(m, &mut o, imgproc::COLOR_GRAY2BGR, 0)?;
            o
        }
        _ => {
            return Err(SourceError::Format {
                path: path.into(),
                what: format!(
                    "expected an 8-bit colour image, got {} channel(s) of depth code {}",
                    m.channels(),
                    m.depth()
                ),
            })
        }
    };
    let bgr = if bgr.is_continuous() {
        bgr
    } else {
        bgr.try_clone()?
    };
    Ok(OwnedFrame {
        width: bgr.cols() as usize,
        height: bgr.rows() as usize,
        bgr: bgr.data_bytes()?.to_vec(),
    })
}

/// A `--intrinsics` value that is not a usable pinhole camera.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BadIntrinsics {
    /// Some comma-separated field is not a number.
    #[error("--intrinsics `{0}` is not four numbers fx,fy,cx,cy")]
    NotNumbers(String),
    /// Numbers, but not four, or not finite, or a focal length not above zero.
    #[error("--intrinsics `{0}` must be four finite numbers fx,fy,cx,cy with fx, fy > 0")]
    Unusable(String),
}

/// Parses `fx,fy,cx,cy` (pixels) of a file, video or V4L2 source: four finite numbers with
/// positive focal lengths (a zero or negative one would flip or collapse the back-projection).
pub fn parse_intrinsics(s: &str) -> Result<[f64; 4], BadIntrinsics> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| BadIntrinsics::NotNumbers(s.to_string()))?;
    match v[..] {
        [fx, fy, cx, cy] if v.iter().all(|x| x.is_finite()) && fx > 0.0 && fy > 0.0 => {
            Ok([fx, fy, cx, cy])
        }
        _ => Err(BadIntrinsics::Unusable(s.to_string())),
    }
}

/// Reads an 8-bit colour image (PNG, JPEG, ...) as BGR.
pub fn read_image(path: &str) -> Result<OwnedFrame, SourceError> {
    let m = decode(path, imgcodecs::IMREAD_COLOR)?;
    mat_to_frame(&m, path)
}

/// Reads a 16-bit single-channel depth PNG (millimetres) of the expected size.
pub fn read_depth_png(path: &str, width: usize, height: usize) -> Result<Vec<u16>, SourceError> {
    let m = decode(path, imgcodecs::IMREAD_ANYDEPTH)?;
    if m.typ() != CV_16UC1 {
        return Err(SourceError::Format {
            path: path.into(),
            what: "expected a 16-bit single-channel depth image in millimetres".into(),
        });
    }
    if m.cols() as usize != width || m.rows() as usize != height {
        return Err(SourceError::Format {
            path: path.into(),
            what: format!(
                "depth is {}x{}, the colour image {width}x{height}",
                m.cols(),
                m.rows()
            ),
        });
    }
    let m = if m.is_continuous() { m } else { m.try_clone()? };
    Ok(m.data_typed::<u16>()?.to_vec())
}

/// The file's bytes, checked whole, decoded by OpenCV. The file is read once here, so what is
/// checked is what is decoded, and a missing file (or a directory) is refused before OpenCV,
/// which would print a warning line of its own.
fn decode(path: &str, flags: i32) -> Result<Mat, SourceError> {
    let bytes = std::fs::read(path).map_err(|_| SourceError::Unreadable(path.into()))?;
    complete(&bytes).map_err(|what| SourceError::Format {
        path: path.into(),
        what,
    })?;
    let m = imgcodecs::imdecode(&Mat::from_slice(&bytes)?, flags)?;
    if m.empty() {
        return Err(SourceError::Unreadable(path.into()));
    }
    Ok(m)
}

/// Refuses a PNG or JPEG file that is cut short or damaged, in words. libpng and libjpeg decode
/// such a file with a line of their own on stderr ("libpng error: Read Error", "Premature end of
/// JPEG file"), which the one clear line of a bad input cannot take back; the checks here are
/// the container's own (PNG chunk lengths and CRCs up to IEND, JPEG's end-of-image marker), so
/// what passes decodes quietly. Other formats are left to OpenCV.
fn complete(bytes: &[u8]) -> Result<(), String> {
    const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
    if bytes.starts_with(&PNG_SIGNATURE) {
        return png_complete(&bytes[PNG_SIGNATURE.len()..], PNG_SIGNATURE.len());
    }
    if bytes.starts_with(&[0xff, 0xd8]) {
        // The end-of-image marker, allowing the padding some encoders write after it.
        let end = bytes.len() - bytes.iter().rev().take_while(|b| **b == 0).count();
        if end < 4 || bytes[end - 2..end] != [0xff, 0xd9] {
            return Err(format!(
                "truncated JPEG: no end-of-image marker in its {} bytes",
                bytes.len()
            ));
        }
    }
    Ok(())
}

/// Walks the chunks of a PNG after its signature (`offset` bytes into the file) up to IEND.
fn png_complete(mut rest: &[u8], mut offset: usize) -> Result<(), String> {
    loop {
        if rest.len() < 12 {
            let where_ = if rest.is_empty() {
                "without an IEND chunk"
            } else {
                "inside a chunk's length, type or CRC"
            };
            return Err(format!(
                "truncated PNG: the file ends at byte {} {where_}",
                offset + rest.len()
            ));
        }
        let len = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]) as usize;
        let kind = String::from_utf8_lossy(&rest[4..8]).into_owned();
        if len > rest.len() - 12 {
            return Err(format!(
                "truncated PNG: chunk {kind} at byte {offset} declares {len} bytes, the file has {} \
                 left",
                rest.len() - 12
            ));
        }
        let crc =
            u32::from_be_bytes([rest[8 + len], rest[9 + len], rest[10 + len], rest[11 + len]]);
        if crc32fast::hash(&rest[4..8 + len]) != crc {
            return Err(format!(
                "damaged PNG: chunk {kind} at byte {offset} fails its CRC"
            ));
        }
        if &rest[4..8] == b"IEND" {
            return Ok(());
        }
        rest = &rest[12 + len..];
        offset += 12 + len;
    }
}

/// Frames from a video file or a V4L2 camera.
#[derive(Debug)]
pub struct Capture {
    cap: videoio::VideoCapture,
    name: String,
    frame: Mat,
}

impl Capture {
    /// Opens a video file.
    pub fn video(path: &str) -> Result<Capture, SourceError> {
        // Refused here: OpenCV and GStreamer would print half a dozen warning lines of their own
        // before giving up on a missing file.
        if !std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
            return Err(SourceError::CannotOpen(format!(
                "video `{path}` (no such file)"
            )));
        }
        let cap = videoio::VideoCapture::from_file(path, videoio::CAP_ANY)?;
        Capture::checked(cap, format!("video `{path}`"))
    }

    /// Opens a V4L2 device (`/dev/videoN`).
    pub fn v4l2(device: &str) -> Result<Capture, SourceError> {
        if std::fs::metadata(device).is_err() {
            return Err(SourceError::CannotOpen(format!(
                "camera `{device}` (V4L2): no such device"
            )));
        }
        let cap = videoio::VideoCapture::from_file(device, videoio::CAP_V4L2)?;
        Capture::checked(cap, format!("camera `{device}` (V4L2)"))
    }

    fn checked(cap: videoio::VideoCapture, name: String) -> Result<Capture, SourceError> {
        if !cap.is_opened()? {
            return Err(SourceError::CannotOpen(name));
        }
        Ok(Capture {
            cap,
            name,
            frame: Mat::default(),
        })
    }

    /// The next frame, `None` at the end of a video.
    pub fn read_frame(&mut self) -> Result<Option<OwnedFrame>, SourceError> {
        if !self.cap.read(&mut self.frame)? || self.frame.empty() {
            return Ok(None);
        }
        mat_to_frame(&self.frame, &self.name).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_video_or_camera_is_refused_before_opencv_opens_it() {
        let e = Capture::video("/nonexistent/run.mp4")
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("video `/nonexistent/run.mp4` (no such file)"),
            "{e}"
        );
        let e = Capture::v4l2("/dev/video_nonexistent")
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("`/dev/video_nonexistent` (V4L2): no such device"),
            "{e}"
        );
    }

    #[test]
    fn intrinsics_are_four_finite_numbers_with_positive_focal_lengths() {
        assert_eq!(
            parse_intrinsics("1060, 1060,640,480"),
            Ok([1060.0, 1060.0, 640.0, 480.0])
        );
        assert_eq!(parse_intrinsics("1,2,-3,-4"), Ok([1.0, 2.0, -3.0, -4.0]));
        for bad in ["", "a,b,c,d", "1060;1060;640;480", "1060,1060,640,x"] {
            assert_eq!(
                parse_intrinsics(bad),
                Err(BadIntrinsics::NotNumbers(bad.to_string()))
            );
        }
        for bad in [
            "1060,1060,640",
            "1060,1060,640,480,1",
            "nan,1060,640,480",
            "1060,inf,640,480",
            "0,1060,640,480",
            "1060,-1,640,480",
            "1060,1060,nan,480",
        ] {
            let e = parse_intrinsics(bad).unwrap_err();
            assert_eq!(e, BadIntrinsics::Unusable(bad.to_string()));
            assert!(e.to_string().starts_with("--intrinsics `"), "{e}");
        }
    }

    #[test]
    fn source_strings_parse_and_unknown_ones_are_refused() {
        assert_eq!(
            "iceoryx2".parse::<SourceSpec>().unwrap(),
            SourceSpec::Iceoryx2
        );
        assert_eq!(
            "file:/tmp/a.png".parse::<SourceSpec>().unwrap(),
            SourceSpec::File("/tmp/a.png".into())
        );
        assert_eq!(
            "v4l2:/dev/video0".parse::<SourceSpec>().unwrap(),
            SourceSpec::V4l2("/dev/video0".into())
        );
        assert!("video:".parse::<SourceSpec>().is_err());
        let e = "rtsp://cam".parse::<SourceSpec>().unwrap_err().to_string();
        assert!(e.contains("unknown source `rtsp://cam`"), "{e}");
    }

    #[test]
    fn missing_and_wrong_files_are_named_in_the_error() {
        let e = read_image("/nonexistent/x.png").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/x.png"), "{e}");
        let dir = std::env::temp_dir().join(format!("perception-src-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let junk = dir.join("junk.png");
        std::fs::write(&junk, b"not a png").unwrap();
        assert!(read_image(junk.to_str().unwrap()).is_err());
        // An 8-bit image is not a depth image.
        let rgb = dir.join("rgb.png");
        let m =
            Mat::new_rows_cols_with_default(4, 4, CV_8UC3, opencv::core::Scalar::all(9.0)).unwrap();
        imgcodecs::imwrite(rgb.to_str().unwrap(), &m, &opencv::core::Vector::new()).unwrap();
        let e = read_depth_png(rgb.to_str().unwrap(), 4, 4)
            .unwrap_err()
            .to_string();
        assert!(e.contains("16-bit"), "{e}");
        let d = dir.join("d.png");
        let m = Mat::new_rows_cols_with_default(4, 5, CV_16UC1, opencv::core::Scalar::all(600.0))
            .unwrap();
        imgcodecs::imwrite(d.to_str().unwrap(), &m, &opencv::core::Vector::new()).unwrap();
        let e = read_depth_png(d.to_str().unwrap(), 4, 4)
            .unwrap_err()
            .to_string();
        assert!(e.contains("depth is 5x4"), "{e}");
        assert_eq!(
            read_depth_png(d.to_str().unwrap(), 5, 4).unwrap(),
            vec![600u16; 20]
        );
        assert!(Capture::video(dir.join("none.avi").to_str().unwrap()).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A 40x30 colour gradient encoded by OpenCV as `ext` (".png", ".jpg").
    fn encoded(ext: &str) -> Vec<u8> {
        let mut m = Mat::new_rows_cols_with_default(30, 40, CV_8UC3, 0.into()).unwrap();
        for r in 0..30 {
            for c in 0..40 {
                *m.at_2d_mut::<opencv::core::Vec3b>(r, c).unwrap() =
                    [(r * 8) as u8, (c * 6) as u8, 128].into();
            }
        }
        let mut buf = opencv::core::Vector::<u8>::new();
        assert!(imgcodecs::imencode(ext, &m, &mut buf, &opencv::core::Vector::new()).unwrap());
        buf.to_vec()
    }

    #[test]
    fn a_whole_png_or_jpeg_passes_and_decodes() {
        for ext in [".png", ".jpg"] {
            let bytes = encoded(ext);
            assert_eq!(complete(&bytes), Ok(()), "{ext}");
            let dir = std::env::temp_dir().join(format!("source_whole_{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let f = dir.join(format!("whole{ext}"));
            std::fs::write(&f, &bytes).unwrap();
            let frame = read_image(f.to_str().unwrap()).unwrap();
            assert_eq!((frame.width, frame.height), (40, 30), "{ext}");
            std::fs::remove_dir_all(&dir).ok();
        }
        // Zero padding after JPEG's end-of-image marker is what some encoders write.
        let mut padded = encoded(".jpg");
        padded.extend([0u8; 16]);
        assert_eq!(complete(&padded), Ok(()));
        // Not PNG or JPEG: left to OpenCV.
        assert_eq!(complete(b"BM not checked here"), Ok(()));
    }

    #[test]
    fn a_png_cut_anywhere_is_refused_in_words() {
        let bytes = encoded(".png");
        // Every cut after the signature: inside every chunk, down to the last byte of IEND's CRC.
        for cut in 8..bytes.len() {
            let e = complete(&bytes[..cut]).unwrap_err();
            assert!(e.starts_with("truncated PNG: "), "cut at {cut}: {e}");
        }
        assert_eq!(
            complete(&bytes[..40]).unwrap_err(),
            "truncated PNG: the file ends at byte 40 inside a chunk's length, type or CRC"
        );
        let e = complete(&bytes[..60]).unwrap_err();
        assert!(
            e.starts_with("truncated PNG: chunk IDAT at byte 33 declares "),
            "{e}"
        );
        let iend = bytes.len() - 12;
        assert_eq!(
            complete(&bytes[..iend]).unwrap_err(),
            format!("truncated PNG: the file ends at byte {iend} without an IEND chunk")
        );
    }

    #[test]
    fn a_png_with_a_flipped_byte_fails_the_chunk_crc() {
        let mut bytes = encoded(".png");
        // IHDR is 25 bytes from byte 8; the first IDAT chunk starts at byte 33, its data at 41.
        assert_eq!(&bytes[37..41], b"IDAT");
        bytes[45] ^= 0x10;
        assert_eq!(
            complete(&bytes),
            Err("damaged PNG: chunk IDAT at byte 33 fails its CRC".to_owned())
        );
    }

    #[test]
    fn a_jpeg_without_its_end_marker_is_refused_and_read_image_says_so() {
        let bytes = encoded(".jpg");
        let cut = &bytes[..bytes.len() / 2];
        let e = complete(cut).unwrap_err();
        assert_eq!(
            e,
            format!(
                "truncated JPEG: no end-of-image marker in its {} bytes",
                cut.len()
            )
        );
        let dir = std::env::temp_dir().join(format!("source_cut_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("cut.jpg");
        std::fs::write(&f, cut).unwrap();
        let e = read_image(f.to_str().unwrap()).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "`{}`: truncated JPEG: no end-of-image marker in its {} bytes",
                f.display(),
                cut.len()
            )
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
