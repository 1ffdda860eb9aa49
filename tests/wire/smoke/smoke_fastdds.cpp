#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <stdexcept>
#include <thread>

#include "SmokePubSubTypes.h"
#include "smoke_endpoint.hpp"

namespace dnmap::smoke {
namespace {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;

class FastEndpoint final : public Endpoint {
 public:
  FastEndpoint(int domain, const std::string& profile_dir, const std::string& write_topic,
               const std::string& read_topic) {
    auto* factory = fdds::DomainParticipantFactory::get_instance();
    const std::string xml = profile_dir + "/fastdds-loopback.xml";
    if (factory->load_XML_profiles_file(xml) != ReturnCode_t::RETCODE_OK) {
      throw std::runtime_error("fastdds: cannot load profile file " + xml);
    }
    participant_ = factory->create_participant_with_profile(domain, "lo_only");
    if (participant_ == nullptr) throw std::runtime_error("fastdds: no participant from lo_only");
    type_.register_type(participant_);
    fdds::TopicQos tqos = fdds::TOPIC_QOS_DEFAULT;
    wtopic_ = participant_->create_topic(write_topic, type_.get_type_name(), tqos);
    rtopic_ = participant_->create_topic(read_topic, type_.get_type_name(), tqos);
    publisher_ = participant_->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
    subscriber_ = participant_->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
    if (!wtopic_ || !rtopic_ || !publisher_ || !subscriber_) {
      throw std::runtime_error("fastdds: cannot create topics or publisher/subscriber");
    }
    // Reliable + transient-local on both sides: the combination that never lost a sample (dds.md).
    fdds::DataWriterQos wqos = fdds::DATAWRITER_QOS_DEFAULT;
    wqos.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    wqos.durability().kind = fdds::TRANSIENT_LOCAL_DURABILITY_QOS;
    wqos.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
    wqos.history().depth = 1;
    writer_ = publisher_->create_datawriter(wtopic_, wqos);
    fdds::DataReaderQos rqos = fdds::DATAREADER_QOS_DEFAULT;
    rqos.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    rqos.durability().kind = fdds::TRANSIENT_LOCAL_DURABILITY_QOS;
    rqos.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
    rqos.history().depth = 1;
    reader_ = subscriber_->create_datareader(rtopic_, rqos);
    if (!writer_ || !reader_) throw std::runtime_error("fastdds: cannot create writer/reader");
  }

  ~FastEndpoint() override {
    participant_->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
  }

  bool wait_matched(std::chrono::milliseconds timeout) override {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      fdds::PublicationMatchedStatus pub;
      fdds::SubscriptionMatchedStatus sub;
      writer_->get_publication_matched_status(pub);
      reader_->get_subscription_matched_status(sub);
      if (pub.current_count > 0 && sub.current_count > 0) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
  }

  void write(const Hello& sample) override {
    dnmap_smoke::Hello out;
    out.id(sample.id);
    out.text(sample.text);
    out.payload(sample.payload);
    if (!writer_->write(&out)) throw std::runtime_error("fastdds: write failed");
  }

  std::optional<Hello> take(std::chrono::milliseconds timeout) override {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      dnmap_smoke::Hello in;
      fdds::SampleInfo info;
      if (reader_->take_next_sample(&in, &info) == ReturnCode_t::RETCODE_OK && info.valid_data) {
        return Hello{in.id(), in.text(), in.payload()};
      }
      reader_->wait_for_unread_message(eprosima::fastrtps::Duration_t(0, 50'000'000));
    }
    return std::nullopt;
  }

 private:
  fdds::TypeSupport type_{new dnmap_smoke::HelloPubSubType()};
  fdds::DomainParticipant* participant_ = nullptr;
  fdds::Topic* wtopic_ = nullptr;
  fdds::Topic* rtopic_ = nullptr;
  fdds::Publisher* publisher_ = nullptr;
  fdds::Subscriber* subscriber_ = nullptr;
  fdds::DataWriter* writer_ = nullptr;
  fdds::DataReader* reader_ = nullptr;
};

}  // namespace

std::unique_ptr<Endpoint> make_fastdds_endpoint(int domain, const std::string& profile_dir,
                                                const std::string& write_topic,
                                                const std::string& read_topic) {
  return std::make_unique<FastEndpoint>(domain, profile_dir, write_topic, read_topic);
}

}  // namespace dnmap::smoke
