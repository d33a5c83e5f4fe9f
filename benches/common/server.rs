//! `himap serve` (the release binary) as a child process on a loopback port,
//! for the benches that measure the server from outside: its address from
//! its `listening` log line, its RSS from /proc; killed when dropped.

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

pub struct Server {
    child: Child,
    pub addr: String,
    /// The gRPC listener's address, when it has one.
    #[allow(dead_code)]
    pub grpc_addr: Option<String>,
}

impl Server {
    /// Starts the server with these `HIMAP_*` settings over the defaults.
    pub fn start(env: &[(&str, String)]) -> Server {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_himap"));
        cmd.arg("serve")
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env_remove("RUST_LOG")
            .env("HIMAP_SERVER__LISTEN", "127.0.0.1:0")
            .env("HIMAP_SERVER__GRPC_LISTEN", "127.0.0.1:0")
            .env("HIMAP_LOG__FORMAT", "json")
            .env("HIMAP_LOG__LEVEL", "warn,himap::service::startup=info")
            // Each bench measures its own server: no session store unless
            // it names one (`HIMAP_SESSIONS__STORE` in `env`).
            .env("HIMAP_SESSIONS__STORE", "memory");
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child =
            cmd.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().expect("target/release/himap serve starts");
        let mut lines = BufReader::new(child.stderr.take().expect("stderr")).lines();
        let (addr, grpc_addr) = loop {
            let line = lines.next().expect("the server logs its address").expect("log line");
            let v: Value = serde_json::from_str(&line).unwrap_or_default();
            if v["fields"]["message"] == "listening" {
                let grpc = v["fields"]["grpc_addr"].as_str().filter(|a| !a.is_empty()).map(str::to_owned);
                break (v["fields"]["addr"].as_str().expect("addr").to_string(), grpc);
            }
        };
        // Keep draining the log so the server never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines.map_while(Result::ok) {});
        Server { child, addr, grpc_addr }
    }

    #[allow(dead_code)]
    pub fn rss_mib(&self) -> f64 {
        let statm = std::fs::read_to_string(format!("/proc/{}/statm", self.child.id())).unwrap_or_default();
        let pages: f64 = statm.split_whitespace().nth(1).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
        // SAFETY: sysconf has no preconditions.
        pages * unsafe { libc::sysconf(libc::_SC_PAGESIZE) } as f64 / (1 << 20) as f64
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
