#include "sharpct/io/output_set.hpp"

#include "sharpct/error.hpp"

#include <gtest/gtest.h>

#include "support/temp_dir.hpp"

#include <unistd.h>

#include <fstream>
#include <iterator>
#include <set>
#include <stdexcept>
#include <string>

namespace fs = std::filesystem;
using sharpct::IoError;
using sharpct::ValueError;
using sharpct::io::OutputSet;

namespace {

class OutputSetTest : public sharpct_test::TempDirTest {
protected:
    OutputSetTest() : TempDirTest("sharpct-output-set") {}
};

void writeText(const fs::path& p, const std::string& text) {
    std::ofstream out(p, std::ios::binary);
    out << text;
    ASSERT_TRUE(out.good()) << p;
}

std::string readText(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::set<std::string> listDir(const fs::path& dir) {
    std::set<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename().string());
    return names;
}

}  // namespace

TEST_F(OutputSetTest, TempNameIsHiddenInTheOutputFolderAndFolderIsCreatedOnFirstAdd) {
    const fs::path dir = mDir / "a" / "b";
    OutputSet outputs(dir);
    EXPECT_FALSE(fs::exists(dir)) << "nothing is created before the first add()";
    const fs::path temp = outputs.add("features.ply");
    EXPECT_TRUE(fs::is_directory(dir));
    EXPECT_EQ(temp.parent_path(), dir);
    const std::string prefix = ".features.ply.tmp-" + std::to_string(::getpid()) + "-";
    EXPECT_EQ(temp.filename().string().rfind(prefix, 0), 0u) << temp;
    EXPECT_FALSE(fs::exists(temp)) << "add() only names the file";
    EXPECT_EQ(outputs.finalPath("features.ply"), dir / "features.ply");
}

TEST_F(OutputSetTest, MessagesNameATemporaryByItsFinalPath) {
    OutputSet outputs(mDir / "out");
    const fs::path temp = outputs.add("vertices.ply");
    EXPECT_EQ(sharpct::io::publicPath(temp), mDir / "out" / "vertices.ply");
    EXPECT_EQ(sharpct::io::temporaryFinalName(temp.filename().string()), "vertices.ply");
    // A file inside a writer's temporary folder (convert): the folder it will be moved to.
    const fs::path inFolder = mDir / (std::string(sharpct::io::kTemporaryFolderPrefix) + "12-0-v.mha") / "v.raw";
    EXPECT_EQ(sharpct::io::publicPath(inFolder), mDir / "v.raw");
    // Anything else is left alone, hidden user files included.
    for (const char* name : {"features.ply", ".hidden", ".a.tmp-x-1", ".a.tmp-1", ".tmp-1-2"}) {
        SCOPED_TRACE(name);
        EXPECT_EQ(sharpct::io::publicPath(mDir / name), mDir / name);
        EXPECT_FALSE(sharpct::io::temporaryFinalName(name).has_value());
    }
}

TEST_F(OutputSetTest, CommitRenamesEveryTempAndLeavesNoStrays) {
    {
        OutputSet outputs(mDir);
        writeText(outputs.add("features.ply"), "ply-data");
        writeText(outputs.add("gradients.h5"), "h5-data");
        writeText(outputs.add("summary.json"), "{}");
        outputs.commit();
        EXPECT_TRUE(outputs.committed());
    }
    EXPECT_EQ(listDir(mDir), (std::set<std::string>{"features.ply", "gradients.h5",
                                                     "summary.json"}));
    EXPECT_EQ(readText(mDir / "features.ply"), "ply-data");
    EXPECT_EQ(readText(mDir / "gradients.h5"), "h5-data");
}

TEST_F(OutputSetTest, CommitReplacesExistingFinalFiles) {
    writeText(mDir / "features.ply", "old run");
    {
        OutputSet outputs(mDir);
        writeText(outputs.add("features.ply"), "new run");
        outputs.commit();
    }
    EXPECT_EQ(readText(mDir / "features.ply"), "new run");
    EXPECT_EQ(listDir(mDir), std::set<std::string>{"features.ply"});
}

TEST_F(OutputSetTest, ExceptionMidRunRemovesTempsAndKeepsThePreviousRun) {
    writeText(mDir / "features.ply", "previous run");
    fs::path firstTemp;
    try {
        OutputSet outputs(mDir);
        firstTemp = outputs.add("features.ply");
        writeText(firstTemp, "half of this run");
        writeText(outputs.add("vertices.ply"), "more of this run");
        ASSERT_TRUE(fs::exists(firstTemp));
        throw std::runtime_error("simulated failure before commit");
    } catch (const std::runtime_error&) {
    }
    EXPECT_FALSE(fs::exists(firstTemp));
    EXPECT_EQ(listDir(mDir), std::set<std::string>{"features.ply"});
    EXPECT_EQ(readText(mDir / "features.ply"), "previous run");
}

TEST_F(OutputSetTest, AbandonRemovesTempsNowAndClosesTheSet) {
    OutputSet outputs(mDir);
    const fs::path temp = outputs.add("features.ply");
    writeText(temp, "x");
    outputs.abandon();
    EXPECT_FALSE(fs::exists(temp));
    EXPECT_TRUE(listDir(mDir).empty());
    EXPECT_THROW(outputs.add("other.ply"), std::logic_error);
    EXPECT_THROW(outputs.commit(), std::logic_error);
    outputs.abandon();  // a second call is harmless
}

TEST_F(OutputSetTest, AddAfterCommitIsALogicError) {
    OutputSet outputs(mDir);
    writeText(outputs.add("a.txt"), "a");
    outputs.commit();
    EXPECT_THROW(outputs.add("b.txt"), std::logic_error);
    EXPECT_THROW(outputs.commit(), std::logic_error);
}

TEST_F(OutputSetTest, MissingTempFailsBeforeAnyRename) {
    writeText(mDir / "features.ply", "previous run");
    {
        OutputSet outputs(mDir);
        writeText(outputs.add("features.ply"), "this run");
        outputs.add("gradients.h5");  // never written
        try {
            outputs.commit();
            FAIL() << "commit() must fail";
        } catch (const IoError& e) {
            const std::string msg = e.what();
            EXPECT_NE(msg.find((mDir / "gradients.h5").string()), std::string::npos) << msg;
            EXPECT_NE(msg.find("never written"), std::string::npos) << msg;
        }
        EXPECT_FALSE(outputs.committed());
    }
    EXPECT_EQ(readText(mDir / "features.ply"), "previous run");
    EXPECT_EQ(listDir(mDir), std::set<std::string>{"features.ply"});
}

TEST_F(OutputSetTest, FailedRenameNamesTheFileAndCleansUp) {
    // A non-empty folder where the final file should go: rename(2) cannot replace it.
    fs::create_directories(mDir / "gradients.h5" / "blocker");
    {
        OutputSet outputs(mDir);
        writeText(outputs.add("gradients.h5"), "data");
        try {
            outputs.commit();
            FAIL() << "commit() must fail";
        } catch (const IoError& e) {
            const std::string msg = e.what();
            EXPECT_NE(msg.find((mDir / "gradients.h5").string()), std::string::npos) << msg;
            EXPECT_NE(msg.find("cannot rename"), std::string::npos) << msg;
        }
    }
    EXPECT_EQ(listDir(mDir), std::set<std::string>{"gradients.h5"});
    EXPECT_TRUE(fs::is_directory(mDir / "gradients.h5"));
}

TEST_F(OutputSetTest, RejectsNamesWithFoldersAndDuplicates) {
    OutputSet outputs(mDir);
    EXPECT_THROW(outputs.add("sub/features.ply"), ValueError);
    EXPECT_THROW(outputs.add(""), ValueError);
    EXPECT_THROW(outputs.add(".."), ValueError);
    outputs.add("features.ply");
    try {
        outputs.add("features.ply");
        FAIL() << "duplicate must be rejected";
    } catch (const ValueError& e) {
        EXPECT_NE(std::string(e.what()).find("added twice"), std::string::npos) << e.what();
    }
}

TEST_F(OutputSetTest, UncreatableFolderIsAnIoErrorNamingIt) {
    writeText(mDir / "file", "not a folder");
    OutputSet outputs(mDir / "file" / "out");
    try {
        outputs.add("features.ply");
        FAIL() << "add() must fail";
    } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find((mDir / "file" / "out").string()),
                  std::string::npos)
            << e.what();
    }
}

TEST_F(OutputSetTest, ASecondSetOnALockedFolderIsRefusedUntilTheFirstIsDone) {
    writeText(mDir / "features.ply", "previous run");
    {
        OutputSet a(mDir), b(mDir);
        writeText(a.add("features.ply"), "a");
        try {
            b.add("features.ply");
            ADD_FAILURE() << "the second set got the locked folder";
        } catch (const IoError& e) {
            EXPECT_NE(std::string(e.what()).find("in use by another sharpct run"), std::string::npos) << e.what();
            EXPECT_NE(std::string(e.what()).find(mDir.string()), std::string::npos) << e.what();
        }
        OutputSet c(mDir);
        EXPECT_THROW(c.claimExistingFolder(), IoError);
        a.commit();
        OutputSet d(mDir);  // committed: the folder is free again
        writeText(d.add("features.ply"), "d");
        d.commit();
    }
    EXPECT_EQ(readText(mDir / "features.ply"), "d");
    EXPECT_EQ(listDir(mDir), std::set<std::string>{"features.ply"});
}

TEST_F(OutputSetTest, TemporariesOfAKilledRunAreRemovedWhenTheFolderIsClaimed) {
    // What SIGKILL leaves: hidden temporaries of a process long gone. Other hidden files and
    // names that merely look alike stay.
    for (const char* n : {".features.ply.tmp-99999999-0", ".gradients.h5.tmp-12-3", ".notes",
                          ".a.tmp-x-1", "data.tmp-1-2"})
        writeText(mDir / n, "x");
    OutputSet outputs(mDir);
    outputs.claimExistingFolder();
    EXPECT_EQ(listDir(mDir), (std::set<std::string>{".notes", ".a.tmp-x-1", "data.tmp-1-2"}));
}

TEST_F(OutputSetTest, ACommitKilledHalfWayIsCompletedByTheNextClaim) {
    // What SIGKILL between two renames leaves: the journal, the new features.ply in place, the
    // new summary still a temporary, the old summary gone, the old vertices.ply not yet removed
    // (its removal comes first in the journal, but a killed run may stop anywhere).
    writeText(mDir / "features.ply", "new");
    writeText(mDir / "vertices.ply", "old");
    writeText(mDir / ".summary.json.tmp-4242-1", "new record");
    writeText(mDir / ".sharpct-commit",
              "remove\tsummary.json\nremove\tvertices.ply\nrename\t.features.ply.tmp-4242-0\tfeatures.ply\n"
              "rename\t.summary.json.tmp-4242-1\tsummary.json\n");
    OutputSet next(mDir);
    next.claimExistingFolder();
    EXPECT_EQ(listDir(mDir), (std::set<std::string>{"features.ply", "summary.json"}));
    EXPECT_EQ(readText(mDir / "features.ply"), "new");
    EXPECT_EQ(readText(mDir / "summary.json"), "new record");
}

TEST_F(OutputSetTest, AJournalCannotReachOutsideItsFolder) {
    fs::create_directories(mDir / "out");
    writeText(mDir / "keep.txt", "mine");
    writeText(mDir / "out" / ".sharpct-commit", "remove\t../keep.txt\nrename\t../keep.txt\tx\nremove\t..\n");
    OutputSet next(mDir / "out");
    next.claimExistingFolder();
    EXPECT_EQ(readText(mDir / "keep.txt"), "mine");
    EXPECT_TRUE(fs::is_empty(mDir / "out"));
}

TEST_F(OutputSetTest, TheRecordIsRenamedLastAndStaleOwnedOutputsGo) {
    // A previous run wrote vertices.ply and gradients.h5; this one does not: they would look
    // current beside the new summary. A file the tool does not own stays.
    for (const char* n : {"features.ply", "vertices.ply", "gradients.h5", "summary.json", "scan.nrrd"})
        writeText(mDir / n, "old");
    OutputSet outputs(mDir);
    outputs.setRecord("summary.json", {"features.ply", "vertices.ply", "gradients.h5", "summary.json"});
    writeText(outputs.add("summary.json"), "new record");  // added first, renamed last
    writeText(outputs.add("features.ply"), "new");
    outputs.commit();
    EXPECT_EQ(listDir(mDir), (std::set<std::string>{"features.ply", "summary.json", "scan.nrrd"}));
    EXPECT_EQ(readText(mDir / "summary.json"), "new record");
    EXPECT_EQ(readText(mDir / "scan.nrrd"), "old");
}

TEST_F(OutputSetTest, ARenameFailingMidCommitLeavesNoRecord) {
    // The old record goes first; the new one only after every other file is in place.
    writeText(mDir / "summary.json", "old record");
    OutputSet outputs(mDir);
    outputs.setRecord("summary.json", {"features.ply", "vertices.ply", "summary.json"});
    writeText(outputs.add("features.ply"), "new");
    writeText(outputs.add("vertices.ply"), "new");
    writeText(outputs.add("summary.json"), "new record");
    fs::create_directories(mDir / "vertices.ply" / "in-the-way");  // rename onto a non-empty folder fails
    EXPECT_THROW(outputs.commit(), IoError);
    EXPECT_FALSE(fs::exists(mDir / "summary.json"));
}
