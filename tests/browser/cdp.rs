//! Headless Chromium driven over the DevTools protocol, on a pipe
//! (`--remote-debugging-pipe`: commands in on fd 3, answers out on fd 4, each
//! a JSON message ended by a NUL byte). A pipe needs no port and no WebSocket
//! client, and Chromium exits when this process closes it, so a failed test
//! leaves no browser behind. The few commands the tests use (open a page,
//! evaluate, screenshot) do not justify a CDP crate's generated protocol.

use serde_json::{json, Value};
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::os::fd::{FromRawFd, OwnedFd, RawFd};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const CALL_TIMEOUT: Duration = Duration::from_secs(60);

type Pending = Arc<Mutex<HashMap<u64, Sender<Value>>>>;

pub struct Browser {
    child: Child,
    commands: Mutex<File>,
    pending: Pending,
    next_id: Mutex<u64>,
    /// Console messages and uncaught exceptions of every page, for failure reports.
    pub console: Arc<Mutex<Vec<String>>>,
    _profile: TempDir,
}

/// The Chromium to run: `HIMAP_CHROMIUM`, else `chromium` on the PATH.
pub fn find_chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("HIMAP_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|d| d.join("chromium")).find(|p| p.is_file())
}

/// Two pipes' ends moved above the standard descriptors, close-on-exec, so
/// only the dup2 in the child hands them on.
fn pipe() -> std::io::Result<(OwnedFd, OwnedFd)> {
    let mut fds = [0 as RawFd; 2];
    // SAFETY: `fds` is a valid array of two descriptors for pipe2 to fill.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let high = |fd: RawFd| -> std::io::Result<OwnedFd> {
        // SAFETY: `fd` is open (pipe2 just made it); F_DUPFD_CLOEXEC returns a new one or -1.
        let moved = unsafe { libc::fcntl(fd, libc::F_DUPFD_CLOEXEC, 10) };
        // SAFETY: `fd` is ours and no longer used after this.
        unsafe { libc::close(fd) };
        if moved < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: `moved` is a fresh descriptor that nothing else owns.
        Ok(unsafe { OwnedFd::from_raw_fd(moved) })
    };
    Ok((high(fds[0])?, high(fds[1])?))
}

impl Browser {
    /// Starts headless Chromium with a fresh profile and a `width`x`height` window.
    pub fn launch(chromium: &Path, width: u32, height: u32) -> Result<Browser, String> {
        use std::os::fd::AsRawFd;
        let profile = TempDir::new("chromium-profile").map_err(|e| e.to_string())?;
        let (to_read, to_write) = pipe().map_err(|e| e.to_string())?;
        let (from_read, from_write) = pipe().map_err(|e| e.to_string())?;
        let (child_in, child_out) = (to_read.as_raw_fd(), from_write.as_raw_fd());
        let mut cmd = Command::new(chromium);
        cmd.args([
            "--headless",
            // Root in a container has no user namespace for the sandbox; the pages are our own.
            "--no-sandbox",
            "--remote-debugging-pipe",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-dev-shm-usage",
            // Keep timers and frames at full rate: the frame-rate measurement depends on it.
            "--disable-background-timer-throttling",
            "--disable-renderer-backgrounding",
            "--disable-backgrounding-occluded-windows",
            "--hide-scrollbars",
            "--force-device-scale-factor=1",
        ])
        .arg(format!("--window-size={width},{height}"))
        .arg(format!("--user-data-dir={}", profile.0.display()))
        .arg("about:blank")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
        // SAFETY: between fork and exec only dup2, which is async-signal-safe;
        // dup2 clears close-on-exec on the new descriptors 3 and 4.
        unsafe {
            cmd.pre_exec(move || {
                if libc::dup2(child_in, 3) < 0 || libc::dup2(child_out, 4) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = cmd.spawn().map_err(|e| format!("starting {}: {e}", chromium.display()))?;
        drop((to_read, from_write));
        let pending: Pending = Arc::default();
        let console: Arc<Mutex<Vec<String>>> = Arc::default();
        spawn_reader(File::from(from_read), pending.clone(), console.clone());
        let browser = Browser {
            child,
            commands: Mutex::new(File::from(to_write)),
            pending,
            next_id: Mutex::new(0),
            console,
            _profile: profile,
        };
        browser.call("Browser.getVersion", json!({}), None)?;
        Ok(browser)
    }

    /// One command; its `result`, or its `error` as text.
    pub fn call(&self, method: &str, params: Value, session: Option<&str>) -> Result<Value, String> {
        let (tx, rx) = channel();
        self.send(method, params, session, Some(tx))?;
        let answer =
            rx.recv_timeout(CALL_TIMEOUT).map_err(|_| format!("{method}: no answer within {CALL_TIMEOUT:?}"))?;
        match answer.get("error") {
            Some(e) => Err(format!("{method}: {e}")),
            None => Ok(answer["result"].clone()),
        }
    }

    /// Writes one command; its answer goes to `reply` when given.
    fn send(
        &self,
        method: &str,
        params: Value,
        session: Option<&str>,
        reply: Option<Sender<Value>>,
    ) -> Result<(), String> {
        let id = {
            let mut n = self.next_id.lock().unwrap_or_else(|p| p.into_inner());
            *n += 1;
            *n
        };
        if let Some(tx) = reply {
            self.pending.lock().unwrap_or_else(|p| p.into_inner()).insert(id, tx);
        }
        let mut message = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            message["sessionId"] = json!(s);
        }
        let mut bytes = serde_json::to_vec(&message).map_err(|e| e.to_string())?;
        bytes.push(0);
        self.commands.lock().unwrap_or_else(|p| p.into_inner()).write_all(&bytes).map_err(|e| e.to_string())
    }

    /// A new tab, attached, with its console reported.
    pub fn new_page(&self) -> Result<Page<'_>, String> {
        let target = self.call("Target.createTarget", json!({"url": "about:blank"}), None)?;
        let attached =
            self.call("Target.attachToTarget", json!({"targetId": target["targetId"], "flatten": true}), None)?;
        let session = attached["sessionId"].as_str().ok_or("no session id")?.to_owned();
        let page = Page { browser: self, session };
        page.call("Runtime.enable", json!({}))?;
        page.call("Page.enable", json!({}))?;
        Ok(page)
    }

    pub fn console(&self) -> String {
        self.console.lock().unwrap_or_else(|p| p.into_inner()).join("\n")
    }
}

impl Drop for Browser {
    /// Asks Chromium to close (it ends its helper processes), then makes sure.
    fn drop(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(5);
        // Not awaited: Chromium may exit before it answers.
        if self.send("Browser.close", json!({}), None, None).is_ok() {
            while Instant::now() < deadline && matches!(self.child.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Reads NUL-ended messages: answers go to their caller, console events to the log.
fn spawn_reader(from: File, pending: Pending, console: Arc<Mutex<Vec<String>>>) {
    std::thread::spawn(move || {
        let mut reader = BufReader::new(from);
        let mut buf = Vec::new();
        while matches!(reader.read_until(0, &mut buf), Ok(n) if n > 0) {
            if buf.last() == Some(&0) {
                buf.pop();
            }
            if let Ok(msg) = serde_json::from_slice::<Value>(&buf) {
                if let Some(id) = msg.get("id").and_then(Value::as_u64) {
                    if let Some(tx) = pending.lock().unwrap_or_else(|p| p.into_inner()).remove(&id) {
                        let _ = tx.send(msg);
                    }
                } else if let Some(line) = console_line(&msg) {
                    console.lock().unwrap_or_else(|p| p.into_inner()).push(line);
                }
            }
            buf.clear();
        }
    });
}

fn console_line(msg: &Value) -> Option<String> {
    let p = &msg["params"];
    match msg["method"].as_str()? {
        "Runtime.consoleAPICalled" => {
            let args: Vec<String> = p["args"]
                .as_array()?
                .iter()
                .map(|a| a.get("value").map(|v| v.to_string()).unwrap_or_else(|| a["description"].to_string()))
                .collect();
            Some(format!("console.{}: {}", p["type"].as_str().unwrap_or("log"), args.join(" ")))
        }
        "Runtime.exceptionThrown" => Some(format!("exception: {}", p["exceptionDetails"])),
        _ => None,
    }
}

/// One tab.
pub struct Page<'a> {
    browser: &'a Browser,
    session: String,
}

impl Page<'_> {
    pub fn call(&self, method: &str, params: Value) -> Result<Value, String> {
        self.browser.call(method, params, Some(&self.session))
    }

    /// Loads `url` and waits for its `load` event (module scripts have run by then).
    pub fn navigate(&self, url: &str) -> Result<(), String> {
        self.call("Page.navigate", json!({"url": url}))?;
        self.wait_for("document.readyState === 'complete'", Duration::from_secs(30)).map(|_| ())
    }

    /// The value of a JavaScript expression (a promise is awaited).
    pub fn eval(&self, expression: &str) -> Result<Value, String> {
        let r = self
            .call("Runtime.evaluate", json!({"expression": expression, "awaitPromise": true, "returnByValue": true}))?;
        if let Some(e) = r.get("exceptionDetails") {
            return Err(format!("`{expression}` threw: {e}\n{}", self.browser.console()));
        }
        Ok(r["result"].get("value").cloned().unwrap_or(Value::Null))
    }

    /// Polls `expression` every 50 ms until it is truthy; returns its value.
    pub fn wait_for(&self, expression: &str, within: Duration) -> Result<Value, String> {
        let deadline = Instant::now() + within;
        loop {
            let v = self.eval(expression)?;
            let truthy =
                !matches!(&v, Value::Null | Value::Bool(false)) && v.as_f64() != Some(0.0) && v.as_str() != Some("");
            if truthy {
                return Ok(v);
            }
            if Instant::now() > deadline {
                return Err(format!("`{expression}` still {v} after {within:?}\n{}", self.browser.console()));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A PNG of the viewport.
    pub fn screenshot(&self) -> Result<Vec<u8>, String> {
        use base64::Engine;
        let r = self.call("Page.captureScreenshot", json!({"format": "png"}))?;
        let data = r["data"].as_str().ok_or("no screenshot data")?;
        base64::engine::general_purpose::STANDARD.decode(data).map_err(|e| e.to_string())
    }
}

/// A directory removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(name: &str) -> std::io::Result<TempDir> {
        static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let dir = std::env::temp_dir().join(format!("himap-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)?;
        Ok(TempDir(dir))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
