#include <dds/dds.h>

#include <map>
#include <mutex>
#include <stdexcept>
#include <thread>

#include "Smoke.h"
#include "smoke_endpoint.hpp"

namespace dnmap::smoke {
namespace {

// Cyclone allows one dds_create_domain per id and process; endpoints share it by reference count.
struct DomainRegistry {
  std::mutex mutex;
  std::map<dds_domainid_t, std::pair<dds_entity_t, int>> domains;
};
DomainRegistry& registry() {
  static DomainRegistry r;
  return r;
}

void check(dds_entity_t e, const char* what) {
  if (e < 0) throw std::runtime_error(std::string("cyclonedds: ") + what + ": " + dds_strretcode(e));
}

class CycloneEndpoint final : public Endpoint {
 public:
  CycloneEndpoint(int domain, const std::string& profile_dir, const std::string& write_topic,
                  const std::string& read_topic) {
    // The domain gets the loopback config explicitly, whatever CYCLONEDDS_URI says.
    const std::string uri = "file://" + profile_dir + "/cyclonedds-loopback.xml";
    domain_id_ = static_cast<dds_domainid_t>(domain);
    {
      std::lock_guard lock(registry().mutex);
      auto& [handle, count] = registry().domains[domain_id_];
      if (count == 0) {
        handle = dds_create_domain(domain_id_, uri.c_str());
        if (handle < 0) registry().domains.erase(domain_id_);
        check(handle, "create_domain");
      }
      ++count;
    }
    participant_ = dds_create_participant(static_cast<dds_domainid_t>(domain), nullptr, nullptr);
    check(participant_, "create_participant");
    const dds_entity_t wtopic =
        dds_create_topic(participant_, &dnmap_smoke_Hello_desc, write_topic.c_str(), nullptr, nullptr);
    check(wtopic, "create_topic");
    const dds_entity_t rtopic =
        dds_create_topic(participant_, &dnmap_smoke_Hello_desc, read_topic.c_str(), nullptr, nullptr);
    check(rtopic, "create_topic");
    dds_qos_t* qos = dds_create_qos();
    dds_qset_reliability(qos, DDS_RELIABILITY_RELIABLE, DDS_SECS(10));
    dds_qset_durability(qos, DDS_DURABILITY_TRANSIENT_LOCAL);
    dds_qset_history(qos, DDS_HISTORY_KEEP_LAST, 1);
    // Cyclone serves late joiners from the durability service history, not the writer's.
    dds_qset_durability_service(qos, 0, DDS_HISTORY_KEEP_LAST, 1, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED,
                                DDS_LENGTH_UNLIMITED);
    writer_ = dds_create_writer(participant_, wtopic, qos, nullptr);
    reader_ = dds_create_reader(participant_, rtopic, qos, nullptr);
    dds_delete_qos(qos);
    check(writer_, "create_writer");
    check(reader_, "create_reader");
  }

  ~CycloneEndpoint() override {
    dds_delete(participant_);
    std::lock_guard lock(registry().mutex);
    auto it = registry().domains.find(domain_id_);
    if (--it->second.second == 0) {
      dds_delete(it->second.first);
      registry().domains.erase(it);
    }
  }

  bool wait_matched(std::chrono::milliseconds timeout) override {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      dds_publication_matched_status_t pub{};
      dds_subscription_matched_status_t sub{};
      dds_get_publication_matched_status(writer_, &pub);
      dds_get_subscription_matched_status(reader_, &sub);
      if (pub.current_count > 0 && sub.current_count > 0) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
  }

  void write(const Hello& sample) override {
    dnmap_smoke_Hello out{};
    out.id = sample.id;
    out.text = const_cast<char*>(sample.text.c_str());
    out.payload._length = out.payload._maximum = static_cast<uint32_t>(sample.payload.size());
    out.payload._buffer = const_cast<uint8_t*>(sample.payload.data());
    out.payload._release = false;
    const dds_return_t rc = dds_write(writer_, &out);
    if (rc < 0) throw std::runtime_error(std::string("cyclonedds: write: ") + dds_strretcode(rc));
  }

  std::optional<Hello> take(std::chrono::milliseconds timeout) override {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      void* samples[1] = {nullptr};
      dds_sample_info_t info[1];
      const dds_return_t n = dds_take(reader_, samples, info, 1, 1);
      if (n > 0) {
        std::optional<Hello> result;
        if (info[0].valid_data) {
          const auto* in = static_cast<const dnmap_smoke_Hello*>(samples[0]);
          result =
              Hello{in->id, in->text ? in->text : "",
                    std::vector<uint8_t>(in->payload._buffer, in->payload._buffer + in->payload._length)};
        }
        dds_return_loan(reader_, samples, n);
        if (result) return result;
        continue;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return std::nullopt;
  }

 private:
  dds_domainid_t domain_id_ = 0;
  dds_entity_t participant_ = 0;
  dds_entity_t writer_ = 0;
  dds_entity_t reader_ = 0;
};

}  // namespace

std::unique_ptr<Endpoint> make_cyclone_endpoint(int domain, const std::string& profile_dir,
                                                const std::string& write_topic,
                                                const std::string& read_topic) {
  return std::make_unique<CycloneEndpoint>(domain, profile_dir, write_topic, read_topic);
}

}  // namespace dnmap::smoke
