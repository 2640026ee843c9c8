//! Output a person can look at: EXR images with named channels, PNG previews, colour maps with a
//! legend.

pub mod colormap;
pub mod exr;
pub mod font;
pub mod html;
pub mod plot;
pub mod png;
pub mod svg;

/// Errors of the report writers; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Writing an EXR file failed.
    #[error("{path}: writing EXR: {message}")]
    Exr {
        /// The file.
        path: String,
        /// The encoder's message.
        message: String,
    },
    /// Writing a PNG file failed.
    #[error("{path}: writing PNG: {message}")]
    Png {
        /// The file.
        path: String,
        /// The encoder's or file system's message.
        message: String,
    },
    /// A channel's sample count does not match the image size.
    #[error("channel {name:?} has {got} samples, the {width}x{height} image needs {want}")]
    ChannelSize {
        /// Channel name.
        name: String,
        /// Samples given.
        got: usize,
        /// Samples needed.
        want: usize,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
}
