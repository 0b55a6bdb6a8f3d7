//! A second thread for the harmonic solver's two-thread passes, kept running between them.
//!
//! A two-thread solve hands half of a pass to another thread a dozen or more times (400 x 400)
//! to a few dozen times (1200 x 1000), each time for 0.1-10 ms. Starting a thread for each
//! (`std::thread::scope`) costs about 50 µs on the build machine, and a pool whose idle workers
//! sleep at once (rayon) pays a futex wake-up of similar size, which showed in the short
//! passes (the output at 1200 x 1000: 3.1 ms with spawned threads, 4.8 ms with rayon). Here
//! one helper thread, started with the first two-thread solve, waits for work by spinning
//! with `yield_now` (other runnable threads still get the core) for [`SPIN`] after its last
//! job, which covers the longest single-thread stretch of a solve (the coarse levels of a
//! cycle), and then parks until the next job.
//!
//! [`join`] runs `a` on the helper and `b` on the caller and returns when both are done, like
//! a scoped thread. If the helper is already busy (a `join` inside a job, or two solves on
//! two threads at once), both closures run on the caller, one after the other: the result is
//! the same, only slower.

use std::any::Any;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU8, Ordering};
use std::sync::{Mutex, OnceLock};
use std::thread::Thread;
use std::time::{Duration, Instant};

/// How long the helper keeps looking for the next job after its last one before it parks.
pub const SPIN: Duration = Duration::from_millis(20);

const IDLE: u8 = 0;
const READY: u8 = 1;
const DONE: u8 = 2;

/// The job slot shared by the caller of [`join`] and the helper thread.
struct Helper {
    /// IDLE (no job), READY (a job is in `job`), DONE (the helper has finished it).
    state: AtomicU8,
    /// Held by the caller of [`join`] from submitting a job until it has seen it done.
    busy: AtomicBool,
    /// The job: a pointer to the caller's [`Job`], valid from READY until DONE.
    job: AtomicPtr<Job>,
    /// A panic of the last job, for the caller to resume.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
    thread: Thread,
}

/// A type-erased `FnOnce` that lives on the caller's stack for the duration of one [`join`].
struct Job {
    run: unsafe fn(*mut ()),
    data: *mut (),
}

impl Job {
    /// The job that runs `f` (taken out of the option) once.
    fn new<F: FnOnce()>(f: &mut Option<F>) -> Self {
        Job {
            run: call_once::<F>,
            data: f as *mut Option<F> as *mut (),
        }
    }
}

/// Runs the `Option<F>` behind `data` once.
///
/// # Safety
/// `data` points to a live `Option<F>` that nobody else accesses during the call.
unsafe fn call_once<F: FnOnce()>(data: *mut ()) {
    // SAFETY: the caller guarantees `data` is an exclusive `&mut Option<F>`.
    if let Some(f) = unsafe { (*(data as *mut Option<F>)).take() } {
        f();
    }
}

fn helper() -> &'static Helper {
    static HELPER: OnceLock<&'static Helper> = OnceLock::new();
    HELPER.get_or_init(|| {
        let (tx, rx) = std::sync::mpsc::channel::<&'static Helper>();
        let handle = std::thread::Builder::new()
            .name("harmonic-pair".into())
            .spawn(move || {
                let h = rx.recv().expect("the helper's slot arrives");
                serve(h)
            })
            .expect("the solver's second thread starts");
        let h: &'static Helper = Box::leak(Box::new(Helper {
            state: AtomicU8::new(IDLE),
            busy: AtomicBool::new(false),
            job: AtomicPtr::new(std::ptr::null_mut()),
            panic: Mutex::new(None),
            thread: handle.thread().clone(),
        }));
        tx.send(h)
            .expect("the helper thread is waiting for its slot");
        h
    })
}

/// The helper thread's loop: wait for READY, run the job, publish DONE.
fn serve(h: &'static Helper) -> ! {
    let mut last = Instant::now();
    loop {
        while h.state.load(Ordering::Acquire) != READY {
            if last.elapsed() < SPIN {
                std::thread::yield_now();
            } else {
                // `unpark` before `park` makes `park` return at once, so a job submitted
                // between the check above and this call is not missed.
                std::thread::park();
            }
        }
        let job = h.job.load(Ordering::Acquire);
        // SAFETY: READY was published (Release) after `job` was set to the caller's live
        // `Job`, and the caller does not touch it or return before it sees DONE.
        let result = catch_unwind(AssertUnwindSafe(|| unsafe { ((*job).run)((*job).data) }));
        if let Err(p) = result {
            *h.panic.lock().unwrap_or_else(|e| e.into_inner()) = Some(p);
        }
        h.state.store(DONE, Ordering::Release);
        last = Instant::now();
    }
}

/// Runs `a` and `b` (which own disjoint data) at the same time, `a` on the helper thread and
/// `b` on this one, and returns when both have finished; a panic in either is resumed here.
pub fn join(a: impl FnOnce() + Send, b: impl FnOnce()) {
    let h = helper();
    if h.busy.swap(true, Ordering::Acquire) {
        a();
        b();
        return;
    }
    let mut a = Some(a);
    let job = Job::new(&mut a);
    h.job
        .store(&job as *const Job as *mut Job, Ordering::Relaxed);
    h.state.store(READY, Ordering::Release);
    h.thread.unpark();
    // The helper must be waited for even if `b` panics: it is using `a`, which lives here.
    let mine = catch_unwind(AssertUnwindSafe(b));
    while h.state.load(Ordering::Acquire) != DONE {
        std::thread::yield_now();
    }
    h.state.store(IDLE, Ordering::Relaxed);
    let theirs = h.panic.lock().unwrap_or_else(|e| e.into_inner()).take();
    h.busy.store(false, Ordering::Release);
    if let Err(p) = mine {
        resume_unwind(p);
    }
    if let Some(p) = theirs {
        resume_unwind(p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_halves_run_and_see_their_own_data() {
        let (mut x, mut y) = (vec![0u32; 1000], vec![0u32; 1000]);
        for round in 1..=200u32 {
            join(
                || x.iter_mut().for_each(|v| *v += round),
                || y.iter_mut().for_each(|v| *v += 2 * round),
            );
        }
        let s: u32 = (1..=200).sum();
        assert!(x.iter().all(|&v| v == s) && y.iter().all(|&v| v == 2 * s));
    }

    #[test]
    fn a_join_inside_a_job_runs_on_the_caller() {
        let mut out = [0u32; 4];
        let (l, r) = out.split_at_mut(2);
        join(
            || {
                let (a, b) = l.split_at_mut(1);
                join(|| a[0] = 1, || b[0] = 2)
            },
            || {
                let (a, b) = r.split_at_mut(1);
                join(|| a[0] = 3, || b[0] = 4)
            },
        );
        assert_eq!(out, [1, 2, 3, 4]);
    }

    #[test]
    fn a_panic_in_the_helper_reaches_the_caller_and_the_helper_survives() {
        let r = catch_unwind(|| join(|| panic!("job failed"), || {}));
        assert!(r.is_err(), "the helper's panic must reach the caller");
        let mut v = 0;
        join(|| v = 7, || {});
        assert_eq!(v, 7, "the helper runs the next job");
    }
}
