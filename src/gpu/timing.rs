//! Timestamp queries: GPU time between two points of a command buffer.

use std::sync::Arc;

use ash::vk;

use super::device::Device;
use super::error::{Error, Result, VkContext};

/// A pool of `count` timestamp queries on the compute queue. Reading honours `timestampValidBits`
/// (the counter wraps at 2^bits) and `timestampPeriod` (ns per tick).
pub struct Timestamps {
    device: Arc<Device>,
    pub(crate) pool: vk::QueryPool,
    /// Number of queries.
    pub count: u32,
    /// Nanoseconds per tick.
    pub period_ns: f64,
    /// Mask of the valid timestamp bits.
    mask: u64,
}

impl Timestamps {
    /// A pool of `count` timestamps; refuses a queue family without timestamp support.
    pub fn new(device: &Arc<Device>, count: u32) -> Result<Self> {
        let bits = device.info.timestamp_valid_bits;
        if bits == 0 {
            return Err(Error::NoTimestamps {
                device: device.info.name.clone(),
                family: device.queue_family,
            });
        }
        if count == 0 {
            return Err(Error::Invalid("timestamp pool of 0 queries".into()));
        }
        let info = vk::QueryPoolCreateInfo::default()
            .query_type(vk::QueryType::TIMESTAMP)
            .query_count(count);
        // SAFETY: valid create info; destroyed in Drop.
        let pool = unsafe { device.raw().create_query_pool(&info, None) }
            .vk("vkCreateQueryPool", "timestamps")?;
        device.set_name(pool, "timestamps");
        let mask = if bits >= 64 {
            u64::MAX
        } else {
            (1u64 << bits) - 1
        };
        Ok(Self {
            device: device.clone(),
            pool,
            count,
            period_ns: device.info.timestamp_period_ns as f64,
            mask,
        })
    }

    /// Raw tick values of queries `0..count` (which must all have been written), waiting until all
    /// are available.
    pub fn ticks(&self, count: u32) -> Result<Vec<u64>> {
        if count == 0 || count > self.count {
            return Err(Error::Invalid(format!(
                "reading {count} of {} timestamps",
                self.count
            )));
        }
        let mut data = vec![0u64; count as usize];
        // SAFETY: `data` holds `count` 64-bit results; every query was written by a finished
        // submission (WAIT makes the driver wait otherwise).
        unsafe {
            self.device.raw().get_query_pool_results(
                self.pool,
                0,
                &mut data,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .vk("vkGetQueryPoolResults", "timestamps")?;
        Ok(data.into_iter().map(|t| t & self.mask).collect())
    }

    /// Nanoseconds from tick `a` to tick `b` (wrap-around of the valid bits handled).
    pub fn elapsed_ns(&self, a: u64, b: u64) -> f64 {
        (b.wrapping_sub(a) & self.mask) as f64 * self.period_ns
    }

    /// Nanoseconds between query pairs `(i, i+1)` for `i` in `pairs` (read in one call).
    pub fn intervals_ns(&self, pairs: impl IntoIterator<Item = u32>) -> Result<Vec<f64>> {
        let pairs: Vec<u32> = pairs.into_iter().collect();
        let needed = pairs
            .iter()
            .map(|&i| i.saturating_add(2))
            .max()
            .unwrap_or(0)
            .min(self.count);
        if needed == 0 {
            return Ok(Vec::new());
        }
        let t = self.ticks(needed)?;
        pairs
            .into_iter()
            .map(|i| {
                let (a, b) = (i as usize, i as usize + 1);
                if b >= t.len() {
                    return Err(Error::Invalid(format!(
                        "timestamp pair {i} out of {} queries",
                        t.len()
                    )));
                }
                Ok(self.elapsed_ns(t[a], t[b]))
            })
            .collect()
    }
}

impl Drop for Timestamps {
    fn drop(&mut self) {
        // SAFETY: submissions using the pool have completed (every submission waits on its fence).
        unsafe { self.device.raw().destroy_query_pool(self.pool, None) };
    }
}
