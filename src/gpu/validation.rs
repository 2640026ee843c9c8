//! The `VK_EXT_debug_utils` messenger and the log of every warning and error message it receives.
//! GPU tests assert that the log is empty at the end; a check that only printed would not be one.

use std::ffi::{c_void, CStr};
use std::sync::Mutex;

use ash::vk;

/// Message ids that are recorded but not counted as failures, each with the reason. Keep it empty
/// unless a message is a known false positive of the installed layer; every entry needs a why.
pub const IGNORED_MESSAGE_IDS: &[(&str, &str)] = &[];

/// One message from the validation layer (or the loader/driver through debug utils).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Message {
    /// "error", "warning", "info" or "verbose".
    pub severity: &'static str,
    /// The message id name, e.g. `VUID-VkBufferCreateInfo-usage-requiredbitmask`.
    pub id: String,
    /// The text.
    pub text: String,
    /// Of type GENERAL only (not VALIDATION or PERFORMANCE): the loader's or a driver's own
    /// message, e.g. about a driver manifest whose library is missing — not about this program's
    /// use of the API. Runs without `--validation` print these instead of failing
    /// (`cli::common::check_validation`); with it, and in every test, they fail like the rest.
    #[serde(default)]
    pub general: bool,
}

impl std::fmt::Display for Message {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{}] {}: {}", self.severity, self.id, self.text)
    }
}

/// Every warning and error received, in order. Shared by the messenger callback (through its user
/// data pointer) and the code that checks it.
#[derive(Debug, Default)]
pub struct MessageLog {
    messages: Mutex<Vec<Message>>,
}

impl MessageLog {
    /// Record a message (also used by the runtime itself, e.g. for allocator leaks).
    pub fn push(&self, m: Message) {
        if let Ok(mut v) = self.messages.lock() {
            v.push(m);
        }
    }

    /// A copy of every message so far.
    pub fn messages(&self) -> Vec<Message> {
        self.messages.lock().map(|v| v.clone()).unwrap_or_default()
    }

    /// The messages that count as failures (errors and warnings not in [`IGNORED_MESSAGE_IDS`]).
    pub fn failures(&self) -> Vec<Message> {
        self.messages()
            .into_iter()
            .filter(|m| matches!(m.severity, "error" | "warning"))
            .filter(|m| !IGNORED_MESSAGE_IDS.iter().any(|(id, _)| *id == m.id))
            .collect()
    }

    /// Forget every message (a test that planted an error clears it after checking).
    pub fn clear(&self) {
        if let Ok(mut v) = self.messages.lock() {
            v.clear();
        }
    }
}

/// The messenger settings: warnings and errors of every type.
pub(crate) fn messenger_info(log: &MessageLog) -> vk::DebugUtilsMessengerCreateInfoEXT<'static> {
    vk::DebugUtilsMessengerCreateInfoEXT::default()
        .message_severity(
            vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
        )
        .message_type(
            vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
        )
        .pfn_user_callback(Some(callback))
        .user_data(log as *const MessageLog as *mut c_void)
}

/// Called by the layer on any thread. The user data is a `*const MessageLog` that outlives the
/// messenger and the instance (the instance wrapper holds an `Arc` to it and destroys both first).
unsafe extern "system" fn callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    if data.is_null() || user.is_null() {
        return vk::FALSE;
    }
    // SAFETY: the layer passes a valid callback-data struct for the duration of the call, and `user`
    // is the `MessageLog` registered in `messenger_info`, alive until after the messenger is gone.
    let (data, log) = unsafe { (&*data, &*(user as *const MessageLog)) };
    let text = |p: *const std::ffi::c_char| {
        if p.is_null() {
            String::new()
        } else {
            // SAFETY: non-null strings from the layer are NUL-terminated and live for the call.
            unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
        }
    };
    let severity = if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        "error"
    } else if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING) {
        "warning"
    } else if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::INFO) {
        "info"
    } else {
        "verbose"
    };
    let m = Message {
        severity,
        id: text(data.p_message_id_name),
        text: text(data.p_message),
        general: types == vk::DebugUtilsMessageTypeFlagsEXT::GENERAL,
    };
    if std::env::var_os("SIROH_PRINT_VALIDATION").is_some() {
        eprintln!("{m}");
    }
    log.push(m);
    vk::FALSE
}
