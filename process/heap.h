// The process's heap, tuned for MARLA's large, short-lived buffers.
#ifndef MARLA_PROCESS_HEAP_H_
#define MARLA_PROCESS_HEAP_H_

namespace marla {

// PPO updates and the Eigen actor allocate and free buffers of a few hundred KiB to a few MiB
// many times a second (tensors of a minibatch; actor layers whose rows change with the number
// of agents still acting). With glibc's defaults each is either a fresh mmap or, on the heap,
// trimmed back to the system when freed, so its pages fault in again on the next use (what that
// costs `marla eval` of a checkpoint, measured: docs/performance.md).
// The first call raises glibc's mmap and trim thresholds (mallopt) for the whole process, so
// that such buffers stay mapped on the heap; the process keeps at most its largest working set.
// Later calls do nothing. Thread-safe.
void KeepLargeBuffersOnTheHeap();

}  // namespace marla

#endif  // MARLA_PROCESS_HEAP_H_
