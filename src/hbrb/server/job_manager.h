// Training jobs: a bounded queue worked off by one thread, away from the gRPC
// threads, with the memory held by training data capped.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/rpc/service_types.h"
#include "hbrb/train/train.h"

namespace hbrb::server {

using JobProgress = std::function<void(double fraction, const std::string& stage)>;
using JobCancelled = std::function<bool()>;
// Trains a vocabulary from the images' descriptors (moved in); throws
// hbrb::Error (kCancelled when it stopped because `cancelled` returned true).
using TrainerFunction =
    std::function<VocabularyPtr(TrainingSet data, const TrainingJobOptions& options,
                                const JobProgress& progress, const JobCancelled& cancelled)>;

struct JobManagerOptions {
  std::size_t max_queued_jobs = 4;                        // Jobs waiting beyond the running one.
  std::size_t memory_limit_bytes = std::size_t{2} << 30;  // Training data held, all jobs.
  std::size_t max_kept_jobs = 32;                         // Finished jobs remembered (oldest go).
  // Succeeded jobs whose vocabulary is kept (newest first; the active one is
  // always kept): older ones keep their status but can no longer be
  // downloaded or activated (FAILED_PRECONDITION).
  std::size_t max_kept_results = 4;
};

class JobManager {
 public:
  // Receives the status of one job whenever it changes.
  using Listener = std::function<void(const TrainingJob&)>;

  JobManager(TrainerFunction trainer, JobManagerOptions options);
  ~JobManager();  // Cancels running work and joins the worker.
  JobManager(const JobManager&) = delete;
  JobManager& operator=(const JobManager&) = delete;

  bool has_trainer() const { return static_cast<bool>(trainer_); }

  // Memory for an upload being received. Reserve throws Error
  // (kResourceExhausted) when the cap would be exceeded.
  void Reserve(std::size_t bytes);
  void Release(std::size_t bytes);
  // Throws Error (kResourceExhausted) when the queue is full.
  void CheckQueueSpace() const;
  // Bytes of training data held now (uploads in progress and pending jobs).
  std::size_t reserved_bytes() const;
  // Jobs that ended in `state` (kSucceeded, kFailed, kCancelled) since the
  // start, forgotten ones included.
  std::uint64_t ended(JobState state) const;

  // Queues a job; its memory (`memory` bytes, default data.descriptors.size(),
  // already reserved) is released when the job ends. Throws Error
  // (kResourceExhausted) when full.
  std::string Submit(TrainingSet data, const TrainingJobOptions& options,
                     std::optional<std::size_t> memory = std::nullopt);
  // Forgets a job as if it had never been submitted (cancelling it).
  void Discard(const std::string& id);

  TrainingJob Status(const std::string& id) const;  // Throws Error (kNotFound).
  std::vector<TrainingJob> List() const;
  TrainingJob Cancel(const std::string& id);
  // The job's vocabulary; throws kNotFound, or kFailedPrecondition unless it
  // succeeded.
  VocabularyPtr Result(const std::string& id) const;
  // Marks which job's result is served (empty: none).
  void SetActive(const std::string& id);

  // Calls `listener` now with the current status and after every change until
  // Unsubscribe. Callbacks run with the manager's lock held: they must not
  // call back into the manager. Returns a subscription id.
  std::uint64_t Subscribe(const std::string& id, Listener listener);
  void Unsubscribe(std::uint64_t subscription);

 private:
  struct Job {
    TrainingJob status;  // An empty id marks a job discarded while running.
    TrainingSet data;
    std::size_t memory = 0;  // Bytes reserved for data.
    VocabularyPtr result;
    bool cancel_requested = false;
  };

  void WorkerLoop();
  void NotifyLocked(const Job& job);
  Job& FindLocked(const std::string& id) const;
  void ForgetOldLocked();

  const TrainerFunction trainer_;
  const JobManagerOptions options_;
  mutable std::mutex mutex_;
  std::condition_variable work_ready_;
  std::map<std::string, std::unique_ptr<Job>> jobs_;
  std::deque<std::string> queue_;
  std::vector<std::string> order_;  // Job ids, oldest first.
  std::map<std::uint64_t, std::pair<std::string, Listener>> listeners_;
  std::uint64_t next_subscription_ = 1;
  std::uint64_t next_job_ = 1;
  std::size_t reserved_bytes_ = 0;
  std::map<JobState, std::uint64_t> ended_;
  bool stopping_ = false;
  std::thread worker_;
};

}  // namespace hbrb::server
