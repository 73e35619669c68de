/// @file support/expect_throw.hpp
/// @brief EXPECT_THROW_WITH(stmt, Type, "part", ...): the statement throws exactly Type (or a
///        subclass) and the message holds every part — tests check both the type and the text.
#pragma once

#include <gtest/gtest.h>

#include <exception>
#include <string>
#include <vector>

namespace sharpct_test {

// Run f, expect an exception of type E whose message holds every one of `parts`.
template <class E, class F>
void expectThrowWith(F&& f, const std::vector<std::string>& parts) {
    try {
        f();
    } catch (const E& e) {
        const std::string msg = e.what();
        for (const std::string& p : parts)
            EXPECT_NE(msg.find(p), std::string::npos) << "message: " << msg << "\nlacks:   " << p;
        return;
    } catch (const std::exception& e) {
        ADD_FAILURE() << "wrong exception type; message: " << e.what();
        return;
    }
    ADD_FAILURE() << "no exception thrown";
}

}  // namespace sharpct_test

#define EXPECT_THROW_WITH(stmt, E, ...)                                         \
    do {                                                                        \
        SCOPED_TRACE(#stmt);                                                    \
        sharpct_test::expectThrowWith<E>([&] { (void)(stmt); }, {__VA_ARGS__}); \
    } while (false)
