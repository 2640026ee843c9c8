//! OpenEXR output with named channels (one part, scan lines, lossless ZIP compression).

use std::path::Path;

use exr::prelude::{
    AnyChannel, AnyChannels, Encoding, FlatSamples, Image, Layer, LayerAttributes, SmallVec,
    WritableImage,
};

use super::ReportError;

/// Samples of one channel, row-major, row 0 at the top.
#[derive(Clone, Debug)]
pub enum Samples {
    /// 32-bit float samples.
    F32(Vec<f32>),
    /// 32-bit unsigned integer samples (ids, counters).
    U32(Vec<u32>),
}

impl Samples {
    fn len(&self) -> usize {
        match self {
            Samples::F32(v) => v.len(),
            Samples::U32(v) => v.len(),
        }
    }
}

/// A named channel, e.g. `R`, `N.X`, `prim_id`. Dots group channels into layers in viewers (tev
/// shows `N.X N.Y N.Z` as one layer `N`).
#[derive(Clone, Debug)]
pub struct Channel {
    /// Channel name.
    pub name: String,
    /// Samples, `width × height` of them.
    pub samples: Samples,
}

impl Channel {
    /// A float channel.
    pub fn f32(name: &str, v: Vec<f32>) -> Self {
        Self {
            name: name.into(),
            samples: Samples::F32(v),
        }
    }

    /// An unsigned-integer channel.
    pub fn u32(name: &str, v: Vec<u32>) -> Self {
        Self {
            name: name.into(),
            samples: Samples::U32(v),
        }
    }
}

/// Write `channels` as one EXR image of `width × height`.
pub fn write_exr(
    path: &Path,
    width: u32,
    height: u32,
    channels: Vec<Channel>,
) -> Result<(), ReportError> {
    let want = width as usize * height as usize;
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for c in channels {
        if c.samples.len() != want {
            return Err(ReportError::ChannelSize {
                name: c.name,
                got: c.samples.len(),
                want,
                width,
                height,
            });
        }
        let samples = match c.samples {
            Samples::F32(v) => FlatSamples::F32(v),
            Samples::U32(v) => FlatSamples::U32(v),
        };
        list.push(AnyChannel::new(c.name.as_str(), samples));
    }
    let layer = Layer::new(
        (width as usize, height as usize),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(list),
    );
    // Encoded in memory, then written through `outfile` (never a partial file at `path`): the exr
    // crate's own `to_file` removes the file it was writing when a write fails, which must not be
    // the user's path (a device, or the previous image).
    let err = |message: String| ReportError::Exr {
        path: path.display().to_string(),
        message,
    };
    let mut bytes = std::io::Cursor::new(Vec::new());
    Image::from_layer(layer)
        .write()
        .to_buffered(&mut bytes)
        .map_err(|e| err(e.to_string()))?;
    crate::outfile::write_bytes(path, bytes.get_ref()).map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use exr::prelude::{read, FlatSamples, ReadChannels, ReadLayers};

    #[test]
    fn channels_round_trip_with_names_and_types() {
        let dir = std::env::temp_dir().join(format!("siroh-exr-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.exr");
        let (w, h) = (3u32, 2u32);
        let z = vec![1.0, f32::INFINITY, 2.5, 0.0, 7.0, 1e-3];
        let ids = vec![0, u32::MAX, 5, 6, 7, 8];
        write_exr(
            &path,
            w,
            h,
            vec![
                Channel::f32("Z", z.clone()),
                Channel::u32("prim_id", ids.clone()),
                Channel::f32("N.X", vec![0.5; 6]),
            ],
        )
        .unwrap();
        let img = read()
            .no_deep_data()
            .largest_resolution_level()
            .all_channels()
            .all_layers()
            .all_attributes()
            .from_file(&path)
            .unwrap();
        let chans = &img.layer_data[0].channel_data.list;
        let names: Vec<String> = chans.iter().map(|c| c.name.to_string()).collect();
        assert_eq!(names, ["N.X", "Z", "prim_id"]);
        match &chans[1].sample_data {
            FlatSamples::F32(v) => assert_eq!(v, &z),
            other => panic!("Z is {other:?}"),
        }
        match &chans[2].sample_data {
            FlatSamples::U32(v) => assert_eq!(v, &ids),
            other => panic!("prim_id is {other:?}"),
        }
        let e = write_exr(&path, w, h, vec![Channel::f32("R", vec![0.0; 5])])
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"R\" has 5 samples"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
